# @package _global_
# Every artefact of the paper: Figs. 3-7 and Table 1, each study with its own grid.
# Run: python -m pipeline +study=all   (then: python -m pipeline report)
study:
  name: all
  includes: [fig3, fig4, fig5, fig6, fig7, table1]
  sweep: {}
