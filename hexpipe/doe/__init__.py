"""The designed experiment: the fractional factorial and its aliases (design), the cells gathered into one
table (collect, ``hexpipe collect``), the Minitab-equivalent analysis (analysis), the robust statistics
(robust) and the validation of the predicted sets (validation)."""
