"""``python -m coordfit`` runs the ``coordfit`` command line."""
from coordfit.excel_addin.frontends.cli import main

main()
