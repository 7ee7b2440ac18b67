"""The front ends: the ``coordfit`` command line, the Excel functions (xlwings), the
live Run script and the xlwings Lite packaging. Each calls the application layer
(:mod:`coordfit.excel_addin.jobs`) and none imports another, except ``lite``, which
packages the functions and the script."""
