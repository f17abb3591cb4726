"""Static checks of every package's setup.py: each data file it installs exists in the source tree.

A ``glob('scenes/*.yaml')`` of a folder the package does not have installs nothing, silently: a
reader (or a node looking in ``share/PACKAGE/scenes``) is led to files that are not there.
"""
import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SETUPS = sorted([*ROOT.glob('softarm_*/setup.py'), *ROOT.glob('src/*/setup.py')])


def _globs(tree: ast.AST) -> list[str]:
    """The literal patterns of ``glob(...)`` calls (data_files)."""
    return [n.args[0].value for n in ast.walk(tree)
            if isinstance(n, ast.Call) and getattr(n.func, 'id', None) == 'glob'
            and n.args and isinstance(n.args[0], ast.Constant)]


def _package_data(tree: ast.AST) -> list[str]:
    """The patterns of ``package_data={package_name: [...]}`` (relative to the Python package)."""
    out = []
    for n in ast.walk(tree):
        if isinstance(n, ast.keyword) and n.arg == 'package_data' and isinstance(n.value, ast.Dict):
            for v in n.value.values:
                out += [e.value for e in getattr(v, 'elts', []) if isinstance(e, ast.Constant)]
    return out


def test_there_are_packages():
    assert len(SETUPS) >= 6


@pytest.mark.parametrize('setup_py', SETUPS, ids=lambda p: p.parent.name)
def test_every_installed_data_pattern_matches_files(setup_py):
    tree = ast.parse(setup_py.read_text())
    pkg = setup_py.parent
    for pattern in _globs(tree):
        assert sorted(pkg.glob(pattern)), f'{setup_py.relative_to(ROOT)}: glob({pattern!r}) matches no file'
    for pattern in _package_data(tree):
        assert sorted((pkg / pkg.name).glob(pattern)), \
            f'{setup_py.relative_to(ROOT)}: package_data {pattern!r} matches no file in {pkg.name}/'
