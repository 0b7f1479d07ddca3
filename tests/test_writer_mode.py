"""A written scene gets the user's usual folder mode, not mkdtemp's private 0700."""

import os
import stat

from tpmvs.cli.main import main


def test_scene_folder_mode_follows_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        scene = tmp_path / "s"
        argv = [
            "simulate",
            "sphere",
            str(scene),
            "--quiet",
            "--views",
            "1",
            "--resolution",
            "8",
            "8",
        ]
        assert main(argv) == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE(scene.stat().st_mode) == 0o755
    assert stat.S_IMODE((scene / "thermal").stat().st_mode) == 0o755
