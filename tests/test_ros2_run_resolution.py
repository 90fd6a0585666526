"""Installed executables resolve the way `ros2 run crog_ros <exe>` resolves them.

ros2cli is not on the registries here, so this repeats its lookup (ros2run.api): the package
prefix from the ament index, then an executable file with the exact name in lib/crog_ros/.
"""
import os
from importlib.metadata import entry_points

import pytest
from ament_index_python.packages import get_package_prefix

NODES = {"arm", "perception", "grasp_executor", "table_cleaning"}


def declared_executables():
    return sorted(
        ep.name
        for ep in entry_points(group="console_scripts")
        if ep.value.startswith("crog_ros.") and ep.name != "crog"
    )


def ros2_run_lookup(package: str, executable: str) -> str:
    prefix = get_package_prefix(package)
    base = os.path.join(prefix, "lib", package)
    matches = []
    for dirpath, dirnames, filenames in os.walk(base):
        dirnames[:] = [d for d in dirnames if not d.startswith(".")]
        for name in filenames:
            path = os.path.join(dirpath, name)
            if name == executable and os.access(path, os.X_OK):
                matches.append(path)
    if len(matches) != 1:
        raise LookupError(f"{len(matches)} executables named {executable} under {base}")
    return matches[0]


def test_every_node_is_declared_as_an_executable():
    assert NODES <= set(declared_executables())


@pytest.mark.parametrize("exe", sorted(NODES))
def test_node_resolves_like_ros2_run(exe):
    path = ros2_run_lookup("crog_ros", exe)
    assert os.path.basename(path) == exe
    with open(os.path.realpath(path)) as f:
        assert f.read(2) == "#!"


def test_unknown_executable_does_not_resolve():
    with pytest.raises(LookupError):
        ros2_run_lookup("crog_ros", "no_such_node")
