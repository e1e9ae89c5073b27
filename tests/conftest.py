"""Shared fixtures: the plant FMUs, built once per test session."""

from __future__ import annotations

import os
import time

import pytest
from hypothesis import settings

# property tests draw the same examples on every run (as CI must): a failure is reproducible, never a dice roll;
# HYPOTHESIS_PROFILE=explore draws new ones (and keeps what it finds in .hypothesis/)
settings.register_profile("deterministic", derandomize=True, database=None)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))

#: models whose FMUs the session fixture builds (missile_sp: the actuator-less
#: missile, whose nz output has direct feedthrough from its input)
FMU_MODELS = ("missile", "uam", "point_mass", "missile_sp", "acc", "robot3r", "kuka_lwr", "cav", "first_order_plant",
              "two_satellites", "missile_planar", "helicopter_hover", "quadcopter")


@pytest.fixture(scope="session")
def plant_fmus(tmp_path_factory):
    """Build every plant FMU (FMI 2 and 3, CS and ME) into a temporary folder.

    Returns
    -------
    dict
        ``(model, fmi_version, kind) -> Path``, e.g. ``("missile", 2, "cs")``.
        The build time in seconds is stored under the key ``"build_seconds"``
        of the attribute ``plant_fmus.info`` (a dict).
    """
    from testbed.fmubuild import build_fmus

    out = tmp_path_factory.mktemp("fmus")
    t0 = time.perf_counter()
    paths = build_fmus(out, models=FMU_MODELS, fmi_versions=(2, 3), kinds=("cs", "me"))
    built = _FMUs(paths)
    built.info = {"build_seconds": time.perf_counter() - t0, "out_dir": out}
    return built


class _FMUs(dict):
    info: dict


@pytest.fixture(scope="session")
def event_fmus(tmp_path_factory):
    """The conformance test FMUs (events, every variable type; :mod:`testbed.hybridbuild`), FMI 2 and 3, CS and
    ME: ``(model, fmi_version, kind) -> Path``."""
    from testbed.fmubuild import build_fmus
    from testbed.hybridbuild import HYBRID_MODELS

    out = tmp_path_factory.mktemp("event_fmus")
    return build_fmus(out, models=list(HYBRID_MODELS), fmi_versions=(2, 3), kinds=("cs", "me"))


@pytest.fixture
def ctypes_path(monkeypatch):
    """Accessors built inside the test use the ctypes path (``TESTBED_FASTCALL=0``)."""
    from testbed.native import fastcall

    monkeypatch.setenv("TESTBED_FASTCALL", "0")
    fastcall.reset()
    yield
    fastcall.reset()  # the next load reads the variable again, once monkeypatch has restored it


def rebuilt_by_fmpy(fmu, tmp_path):
    """``fmu`` with its binary deleted and rebuilt from ``sources/`` by ``fmpy.build.build_platform_binary``
    (CMake; the test is skipped without it).  Returns the path of the rebuilt FMU."""
    import shutil
    import zipfile

    from fmpy import read_model_description
    from fmpy.build import build_platform_binary

    if shutil.which("cmake") is None:
        pytest.skip("cmake is not installed")
    work = tmp_path / "unz"
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(work)
    # FMI 2.0: <SourceFiles> in the model description; FMI 3.0: sources/buildDescription.xml
    assert read_model_description(str(work)).buildConfigurations
    for lib in (work / "binaries").rglob("*.so"):
        lib.unlink()
    (tmp_path / "build").mkdir()
    build_platform_binary(work.resolve(), build_dir=(tmp_path / "build").resolve())
    assert list((work / "binaries").rglob("*.so"))
    rebuilt = tmp_path / "rebuilt.fmu"
    with zipfile.ZipFile(rebuilt, "w") as zf:
        for p in sorted(work.rglob("*")):
            if p.is_file():
                zf.write(p, p.relative_to(work).as_posix())
    return rebuilt


def same_simulation(a_fmu, b_fmu, skip=()):
    """Simulate both FMUs with fmpy for 1 s on the same smooth inputs; assert equal outputs (1e-12)."""
    import numpy as np
    from fmpy import read_model_description, simulate_fmu

    md = read_model_description(str(a_fmu))
    ins = [v.name for v in md.modelVariables if v.causality == "input"]
    out = [v.name for v in md.modelVariables if v.causality == "output" and v.name not in skip]
    t = np.linspace(0.0, 1.0, 101)
    inp = np.zeros(t.size, np.dtype([("time", float)] + [(n, float) for n in ins]))
    inp["time"] = t
    for k, n in enumerate(ins):
        inp[n] = 0.1 * (k + 1) * np.sin(3.0 * t + k)
    kw = dict(stop_time=1.0, output_interval=0.01, input=inp if ins else None, output=out)
    a, b = simulate_fmu(str(a_fmu), **kw), simulate_fmu(str(b_fmu), **kw)
    for n in out:
        np.testing.assert_allclose(b[n], a[n], rtol=1e-12, atol=1e-12, err_msg=n)
