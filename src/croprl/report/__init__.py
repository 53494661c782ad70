"""`croprl report`: the paper's experiments as report/REPORT.md (`build`), its figures (`figures`)
and learning curves from TensorBoard logs (`curves`)."""
