"""The one-line swap on every shipped campaign with a filter (issue 16): ``"<filter>.fmu" = [false, true]`` gives
the same summary.csv figures and time series (1e-9), the FMU run naming its engine ``fmu (...)``.

The campaigns are shortened (stop time, and where the sweep is large, its runs) to keep CI time low.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from testbed.campaign.runner import run_campaign
from testbed.core import SimulationResult

ROOT = Path(__file__).resolve().parents[1]
CAMPAIGNS = ROOT / "campaigns"


def sweep_fmu(tmp_path, name: str, block: str, stop: float, *, narrow: dict | None = None, zip_: dict | None = None,
              workers: int = 2):
    """Run campaign ``name`` with ``"<block>.fmu" = [false, true]`` added to its grid; compare the pairs."""
    raw = tomllib.loads((CAMPAIGNS / f"{name}.toml").read_text())
    raw["simulation"]["stop_time"] = stop
    sweep = raw.setdefault("sweep", {})
    for key, vals in (narrow or {}).items():  # fewer points of an existing grid axis
        sweep["grid"][key] = vals
    if zip_ is not None:
        sweep["zip"] = zip_
        if not zip_:
            del sweep["zip"]
    sweep.setdefault("grid", {})[f"{block}.fmu"] = [False, True]
    # criteria are claims about the full-length runs, metrics may name the runs a narrowed sweep drops; the
    # comparison is about equality
    raw.pop("criteria", None)
    raw.pop("metrics", None)
    path = tmp_path / f"{name}_fmu.json"
    path.write_text(json.dumps(raw))
    out = tmp_path / "out"
    res = run_campaign(path, out, workers=workers, report=False)
    fkey = f"{block}.fmu"
    pairs: dict = {}
    for r in res.records:
        key = tuple(sorted((k, json.dumps(v)) for k, v in r["params"].items() if k != fkey))
        pairs.setdefault(key, {})[r["params"][fkey]] = r
    assert pairs and all(set(p) == {False, True} for p in pairs.values())
    summary = pd.read_csv(out / "summary.csv")
    for pair in pairs.values():
        py, fm = pair[False], pair[True]
        assert py["status"] != "error" and fm["status"] != "error", (py["message"], fm["message"])
        assert py["status"] == fm["status"], (py["message"], fm["message"])
        if block in py["filters"]:  # a filter (not the controller it feeds) names its engine
            assert fm["filters"][block]["engine"].startswith("fmu ("), fm["filters"][block]
            assert not py["filters"][block]["engine"].startswith("fmu"), py["filters"][block]
        assert set(py["filters"]) == set(fm["filters"])
        for f in py["filters"]:
            for k, v in py["filters"][f].items():
                if k in ("engine", "engine_reason") or "solve_time" in k:
                    continue
                w = fm["filters"][f][k]
                if isinstance(v, float) and math.isfinite(v):
                    assert w == pytest.approx(v, rel=1e-9, abs=1e-12), (f, k)
                else:
                    assert w == v, (f, k)
        ta = SimulationResult.from_csv(out / "runs" / py["run_id"] / "timeseries.csv")
        tb = SimulationResult.from_csv(out / "runs" / fm["run_id"] / "timeseries.csv")
        np.testing.assert_array_equal(ta.time, tb.time)
        cols = [c for c in ta.columns if c in tb.columns]
        assert any(c.startswith(f"{block}.") for c in cols)
        missing = [c for c in ta.columns if c not in tb.columns]
        assert not missing, missing  # the FMU records every column of the Python block
        for c in cols:
            np.testing.assert_allclose(tb[c], ta[c], rtol=1e-9, atol=1e-9, err_msg=c)
        ra = summary[summary["run_id"] == py["run_id"]].iloc[0]
        rb = summary[summary["run_id"] == fm["run_id"]].iloc[0]
        for c in summary.columns:
            if c in ("run_id", "index", fkey, "wall_s") or c.endswith("engine") or "solve_time" in c \
                    or c.endswith("_s") or c == "message":
                continue
            a, b = ra[c], rb[c]
            if isinstance(a, float) and isinstance(b, float):
                if math.isnan(a):
                    assert math.isnan(b), c
                else:
                    assert b == pytest.approx(a, rel=1e-9, abs=1e-12), c
            else:
                assert a == b, c
    return res, summary


def test_acc_pacbf_campaign(tmp_path):
    """PACBF, RACBF (auxiliary states integrated in the FMU's doStep) and the HOCBF with its backup law."""
    res, summary = sweep_fmu(tmp_path, "acc_pacbf", "filt", 12.0)
    assert len(res.records) == 8
    assert set(summary["filt.engine"]) >= {"c"}


def test_intersection_campaign(tmp_path):
    """The PCBF and ECBF runs, straight and left turn (the NMPC comparison has no C form)."""
    geo = ["straight", "straight", "left_turn", "left_turn"]
    res, _ = sweep_fmu(tmp_path, "intersection_pcbf", "filt", 6.0, zip_={
        "filt.kind": ["intersection_pcbf", "intersection_ecbf"] * 2, "filt.geometry": geo, "cars.geometry": geo,
        "timing.geometry": geo, "nominal.v_cmd": [[10.0, 10.0]] * 2 + [[10.0, 7.0]] * 2, "timing.every": [50] * 4})
    assert len(res.records) == 8


def test_uam_campaign(tmp_path):
    sweep_fmu(tmp_path, "uam_terrain", "filt", 4.0)


def test_f16_gcas_campaign(tmp_path):
    """The GCAS PB-CBF on JSBSim: the escape rollout in the FMU, the same commands."""
    res, summary = sweep_fmu(tmp_path, "f16_gcas_qp", "filt", 16.0,
                             narrow={"f16.ic.ic/vc-kts": [550.0], "pilot.gamma_dive_deg": [-45.0]})
    assert (summary["filt.fraction_active"] > 0).all()


_C_FORMS = ["standard", "buffer", "ebr", "ebsb", "ebsf", "socp"]


def test_missile_adaptive_campaign(tmp_path):
    """The reference filter alone as an FMU (inputs: the MRAC's internal signals), every form with a C form."""
    res, summary = sweep_fmu(tmp_path, "missile_adaptive", "filter", 3.0,
                             narrow={"filter.form": _C_FORMS, "fault.effectiveness": [0.5]},
                             zip_={"ctrl.gamma_x": [20.0], "ctrl.gamma_r": [20.0]})
    assert len(res.records) == 2 * len(_C_FORMS)
    assert (summary["filter.fraction_active"] > 0).all()


def test_point_mass_pillar_campaign(tmp_path):
    res, summary = sweep_fmu(tmp_path, "point_mass_pillar", "filter", 5.0,
                             narrow={"filter.form": _C_FORMS}, zip_={"faultx.effectiveness": [0.5],
                                                                       "faulty.effectiveness": [0.5]})
    assert (summary["filter.fraction_active"] > 0).all()


def test_f16_adaptive_campaign(tmp_path):
    """JSBSim F-16 under MRAC with the robust SOCP and the static-buffer filters as FMUs."""
    res, summary = sweep_fmu(tmp_path, "f16_adaptive", "filter", 4.0, narrow={"filter.form": ["buffer", "socp"]},
                             zip_={"fault.effectiveness": [0.5], "cg_weight.amplitude": [0.0],
                                   "cg_x.amplitude": [0.0]})
    assert len(res.records) == 4


def test_mrac_as_an_fmu(tmp_path):
    """The MRAC itself (estimates and reference model as FMU states) swapped for its FMU."""
    res, summary = sweep_fmu(tmp_path, "missile_adaptive", "ctrl", 3.0,
                             narrow={"filter.form": ["socp"], "fault.effectiveness": [0.5]},
                             zip_={"ctrl.gamma_x": [20.0], "ctrl.gamma_r": [20.0]})
    assert len(res.records) == 2
