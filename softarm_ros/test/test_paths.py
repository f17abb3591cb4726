"""softarm_ros.paths: a package's data files, installed first, else from the source tree."""
from __future__ import annotations

from pathlib import Path

from softarm_ros.paths import search_path, share_dir, share_path, source_dir

ROOT = Path(__file__).resolve().parents[2]


def test_installed_files_are_found_in_the_share_directory():
    share = share_dir('softarm_control')
    assert share is not None and (share / 'package.xml').is_file()
    assert share_path('softarm_control', 'config', 'bringup.yaml') == share / 'config' / 'bringup.yaml'


def test_the_source_tree_is_the_fallback():
    assert source_dir('softarm_sim') == ROOT / 'softarm_sim'
    # not installed under share/softarm_sim: the source tree's own file
    assert share_path('softarm_sim', 'setup.cfg') == ROOT / 'softarm_sim' / 'setup.cfg'
    # nowhere: the source tree's path, so that opening it names where it was looked for
    assert share_path('softarm_sim', 'no_such.yaml') == ROOT / 'softarm_sim' / 'no_such.yaml'


def test_a_package_that_is_not_installed():
    assert share_dir('no_such_package') is None and source_dir('no_such_package') is None
    assert search_path('no_such_package', 'config') == []


def test_search_path_lists_each_place_once_installed_first():
    found = search_path('softarm_sim', 'scenes')
    assert found and found[0] == share_dir('softarm_sim') / 'scenes'
    assert len({p.resolve() for p in found}) == len(found)
