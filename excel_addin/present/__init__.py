"""What the results look like, as plain data: sheet layouts, charts, the text report,
the batch summary's sheet, the vocabulary of parameters and text that is never a
formula. Nothing here reads or writes a file."""
