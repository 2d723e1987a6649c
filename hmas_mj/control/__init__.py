"""Physical layer, the control math: linear models and the output-regulation design (``dynamics``),
ECBF rows (``barriers``), the ProxSuite QP (``qp``), the neighbour query (``neighbours``) and the
controllers (``controller``). numpy, scipy and proxsuite only: fed a plain platform spec
(:mod:`hmas_mj.control.platform`), never MuJoCo."""
