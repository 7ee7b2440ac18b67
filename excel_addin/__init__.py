"""coordfit's spreadsheet side: the command line now; workbook I/O and Excel functions build on it.

Importing this package does not import xlwings or openpyxl, so the command
line runs on machines without Excel.
"""
