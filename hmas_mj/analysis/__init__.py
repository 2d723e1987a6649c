"""Analysis of a finished run: metrics on its arrays (``metrics``), and the run folder's writer and
loader (``outputs``)."""
