"""Many runs: sweeps and campaigns (``sweep``, ``campaign``), the paper's tables
(``reproduce``, also behind ``hmas-mj study``), benchmarks (``bench``, ``cvxpy_qp``) and scenario
generation (``generate``)."""
