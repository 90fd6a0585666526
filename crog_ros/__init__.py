"""crog_ros: CLIP-based referring grasp synthesis (CROG) for a dual-UR5e table-cleaning robot."""
from pathlib import Path

__version__ = "0.1.0"


def package_root() -> Path:
    """Folder holding sim/ and models/: the source tree, or share/crog_ros when installed."""
    here = Path(__file__).resolve().parent.parent
    if (here / "sim").is_dir():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("crog_ros"))
    except Exception as err:  # noqa: BLE001 - any lookup failure means the same thing
        raise FileNotFoundError("cannot locate crog_ros assets (sim/, models/)") from err


def sim_dir() -> Path:
    return package_root() / "sim"


def models_dir() -> Path:
    return package_root() / "models"
