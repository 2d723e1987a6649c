"""Many runs: sweeps and campaigns (``sweep``, ``campaign``, ``workers``), the paper's tables
(``reproduce``, ``studies``), benchmarks (``bench``, ``cvxpy_qp``) and scenario generation (``generate``)."""
