"""Example point tables shipped with coordfit (installed as ``coordfit.examples``).

seed1_measured.csv / seed1_reference.csv: Li et al. (2015), Table 1, 8 points, mm.
seed2_before.csv / seed2_after.csv: Fu et al., the 3-point example of the 12-parameter form.
"""
