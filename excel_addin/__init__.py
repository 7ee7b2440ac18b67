"""coordfit's application layer and its front ends.

Installed as ``coordfit.excel_addin``. This level holds the application: the settings
schema (:mod:`.settings`), the job (:mod:`.jobs`, :mod:`.site_job`), what an input holds
(:mod:`.books`, :mod:`.tables`), a job's verdict (:mod:`.verdicts`) and the batch
(:mod:`.batch`, :mod:`.dask_batch`). Two folders are parts of the same layer:
:mod:`.present` lays results out as plain data (it reads and writes no file) and
:mod:`.files` reads and writes them (openpyxl, point files, the output policy); both
use the application's settings, books and tables. Above the layer, :mod:`.frontends`
holds the command line, the Excel functions and the live script.

Importing this package does not import xlwings or openpyxl, so the command line runs on
machines without Excel.
"""
