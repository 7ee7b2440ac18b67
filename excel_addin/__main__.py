"""``python -m excel_addin`` runs the ``coordfit`` command line."""
from .cli import main

main()
