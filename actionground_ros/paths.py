"""Where the package's data files are: a source checkout or an installed share/ folder."""

from __future__ import annotations

from pathlib import Path

PACKAGE = "actionground_ros"


def share_dir() -> Path:
    """The package's data root: the repository in a checkout (editable install,
    tests), else the ament ``share/actionground_ros`` of a colcon install."""
    repo = Path(__file__).resolve().parents[1]
    if (repo / "package.xml").is_file() and (repo / "config").is_dir():
        return repo
    try:
        from ament_index_python.packages import get_package_share_directory
    except ImportError as exc:  # pragma: no cover - only without ROS and outside a checkout
        raise FileNotFoundError("actionground_ros data files not found: run from a checkout "
                                "or a sourced colcon workspace") from exc
    return Path(get_package_share_directory(PACKAGE))


def config_path(name: str) -> Path:
    """Path of a file in the package's ``config/`` folder."""
    return share_dir() / "config" / name
