# The pipeline's one switch, read by dvc.yaml as ${profile} (docs/PIPELINE.md):
#   quick    seconds per stage (tests, smoke runs; the whole pipeline in about two minutes)
#   default  the whole pipeline end to end on a laptop (tens of minutes)
#   paper    the paper's budgets (hours)
# `make demo` runs this profile too (Makefile), so that `dvc status` after it says up to date (dvc.lock is
# committed for it). Switch it by editing this line, or for one experiment: `dvc exp run -S profile=paper`.
profile: quick
