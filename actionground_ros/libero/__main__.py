"""``python -m actionground_ros.libero``: see :mod:`actionground_ros.libero.harness`."""

from .harness import main

raise SystemExit(main())
