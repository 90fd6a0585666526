"""The `crog` program loads only the subcommand it runs."""
import subprocess
import sys


def test_help_lists_every_subcommand_without_loading_torch():
    code = ("import sys\nfrom crog_ros.cli import SUBCOMMANDS, main\ntry:\n    main(['--help'])\n"
            "except SystemExit:\n    pass\nprint('LOADED', 'torch' in sys.modules, "
            "'cv2' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60).stdout
    assert "LOADED False False" in out
    for name in ("data", "train", "evaluate", "fit-selector", "predict", "export"):
        assert name in out


def test_a_subcommand_still_gets_its_full_arguments(capsys):
    from crog_ros.cli import main

    try:
        main(["train", "--help"])
    except SystemExit as stop:
        assert stop.code == 0
    assert "--preset" in capsys.readouterr().out
