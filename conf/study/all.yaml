# @package _global_
# Every paper artefact: Figs. 3-7 and Table 1 (about 1,000 runs).
# Run: python -m pipeline +study=all   (report: data/reports/index.md; the committed reports/
#      is rebuilt by python -m pipeline reproduce, which runs these and the studies beyond the
#      paper: dispersion, sensitivity, optimize, elliptic, fidelity)
study:
  name: all
  includes: [fig3, fig4, fig5, fig6, fig7, table1]
  sweep: {}
