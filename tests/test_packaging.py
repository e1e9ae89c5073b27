"""An installed (non-editable) package finds the project's data folders in its own copy."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_built_package_carries_aircraft_fmus_and_campaigns(tmp_path):
    lib = tmp_path / "lib"
    subprocess.run([sys.executable, "setup.py", "-q", "build_py", "--build-lib", str(lib)], cwd=ROOT, check=True,
                   capture_output=True)
    share = lib / "testbed" / "_share"
    assert (share / "aircraft" / "f16" / "design_models.toml").is_file()
    assert (share / "fmus" / "common" / "plant_api.h").is_file()
    assert (share / "campaigns" / "quickstart.toml").is_file()
    assert not (share / "fmus" / "build").exists()  # build products stay out
    assert (lib / "testbed" / "native" / "csrc" / "fastcall.c").is_file()
    # run from the built tree (no pyproject.toml beside it), the package reads its own copy
    code = ("import testbed.resources as r, testbed.fmubuild as b, testbed.blocks.aircraft_data as j; "
            "print(r.data_root()); print(b.FMU_SOURCES); print(j.PROJECT_ROOT); print(r.in_checkout())")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env={"PYTHONPATH": str(lib), "PATH": ""},
                         check=True, capture_output=True, text=True).stdout.split()
    assert out == [str(share), str(share / "fmus"), str(share), "False"]
