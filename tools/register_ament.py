"""Make the pip-installed crog_ros look like an ament package inside the venv prefix.

`ros2 run crog_ros <exe>` resolves <prefix>/share/ament_index/resource_index/packages/crog_ros and
then an executable <prefix>/lib/crog_ros/<exe>. An editable pip install puts console scripts in
bin/ only, so this links them (and the share/ assets) into the places ament expects.
"""
import os
import sys
from importlib.metadata import entry_points
from pathlib import Path

PACKAGE = "crog_ros"
SHARED = ("package.xml", "sim", "models", "launch", "config")


def link(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    if dst.is_symlink() or dst.exists():
        dst.unlink()
    dst.symlink_to(src)


def main() -> int:
    prefix = Path(sys.prefix)
    source = Path(__file__).resolve().parent.parent
    index = prefix / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE
    index.parent.mkdir(parents=True, exist_ok=True)
    index.touch()
    for name in SHARED:
        if (source / name).exists():
            link(source / name, prefix / "share" / PACKAGE / name)
    lib = prefix / "lib" / PACKAGE
    lib.mkdir(parents=True, exist_ok=True)
    for old in lib.iterdir():
        old.unlink()
    scripts = [ep.name for ep in entry_points(group="console_scripts")
               if ep.value.startswith(PACKAGE)]
    for name in scripts:
        if name == "crog":
            continue  # the CLI is not a node
        exe = prefix / "bin" / name
        if not os.access(exe, os.X_OK):
            raise SystemExit(f"console script {exe} missing: reinstall crog_ros")
        link(exe, lib / name)
    print(f"registered {PACKAGE} in {prefix} with executables: {sorted(set(scripts) - {'crog'})}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
