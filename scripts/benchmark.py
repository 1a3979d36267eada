"""The main job (as the ``eha-benchmark`` command): baselines.benchmark.main.

python scripts/benchmark.py --help
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from baselines.benchmark.main import (  # noqa: E402, F401
    DEFAULT_SCENARIOS,
    ROOT,
    Args,
    build_jobs,
    main,
    parse_args,
)

if __name__ == "__main__":
    raise SystemExit(main())
