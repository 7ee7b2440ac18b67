"""Files in and out: point files, workbooks (openpyxl), the template, import, the report
writer, PDF and printing, and the output policy (never an input, atomic, the umask)."""
