"""The design on paper: the design calculator and its tuning (``design``), and Monte-Carlo
tolerance studies on Dask (``tolerance``)."""
