"""``python -m actionground_ros.sim_demo``: see :mod:`actionground_ros.sim_demo`."""

from .cli import main

raise SystemExit(main())
