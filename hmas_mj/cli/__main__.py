"""``python -m hmas_mj.cli``: the same as ``hmas-mj``."""

from hmas_mj.cli.main import main

raise SystemExit(main())
