"""Locate the package's installed data (config/) the same way on every install.

On a colcon or apt install the ament index knows the package's share folder;
in a source checkout that has not been installed, the folder next to the
package is used. Nothing here assumes a particular venv layout.
"""
from __future__ import annotations

from pathlib import Path

PACKAGE = "mobmanip_ros"


def share_directory() -> Path:
    """The package's share directory (ament index first, then the source tree)."""
    try:
        from ament_index_python.packages import get_package_share_directory
    except ImportError:  # core-only use without ROS installed
        pass
    else:
        try:
            return Path(get_package_share_directory(PACKAGE))
        except (LookupError, OSError):  # not in the index, or AMENT_PREFIX_PATH unset
            pass
    source_root = Path(__file__).resolve().parent.parent
    if (source_root / "config").is_dir():
        return source_root
    raise FileNotFoundError(
        f"{PACKAGE}: no share directory in the ament index (AMENT_PREFIX_PATH) and no source tree at {source_root}")


def config_file(name: str) -> Path:
    """Path of ``config/<name>`` in the package share directory; raises if absent."""
    path = share_directory() / "config" / name
    if not path.is_file():
        raise FileNotFoundError(f"{PACKAGE}: config file {path} not found")
    return path
