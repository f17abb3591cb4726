"""A package's data files, installed or in the source tree: :func:`share_path`.

Installed, a package's data (``config/*.yaml``, scenes, interface files) is in its
``share/PACKAGE`` directory, found through the ament index. Run from a source checkout (plain
``pytest``, benchmarks, a package not built yet) the same files are beside the Python package in
the source tree: ``<source>/PACKAGE/PACKAGE/__init__.py`` → ``<source>/PACKAGE/<parts>``.
No rclpy here (the ROS-free simulator models use it).
"""
from __future__ import annotations

import importlib.util
from pathlib import Path

__all__ = ['share_dir', 'source_dir', 'share_path', 'search_path']


def share_dir(package: str) -> Path | None:
    """``share/PACKAGE`` of the installed package, or ``None`` when the ament index has no such package."""
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:  # pragma: no cover - ament_index_python ships with rclpy
        return None
    try:
        return Path(get_package_share_directory(package))
    except (PackageNotFoundError, LookupError, ValueError):
        return None


def source_dir(package: str) -> Path | None:
    """The source tree's folder of an ament_python ``package`` (the folder above its Python
    package, symlinks resolved), or ``None`` when the Python package cannot be found."""
    try:
        spec = importlib.util.find_spec(package)
    except (ImportError, ValueError):
        return None
    if spec is None or spec.origin is None:
        return None
    return Path(spec.origin).resolve().parents[1]


def search_path(package: str, *parts: str) -> list[Path]:
    """Every existing ``<dir>/<parts>``, installed share directory first, then the source tree's
    (the same file twice counted once)."""
    found: list[Path] = []
    for base in (share_dir(package), source_dir(package)):
        if base is None:
            continue
        p = base.joinpath(*parts)
        if p.exists() and all(p.resolve() != q.resolve() for q in found):
            found.append(p)
    return found


def share_path(package: str, *parts: str) -> Path:
    """``share/PACKAGE/<parts>`` if installed there, else the source tree's ``PACKAGE/<parts>``
    (returned even if it does not exist, so that opening it names the path looked at)."""
    found = search_path(package, *parts)
    if found:
        return found[0]
    src = source_dir(package)
    return (src if src is not None else Path(package)).joinpath(*parts)
