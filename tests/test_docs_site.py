"""The documentation site builds with ``sphinx-build -W`` (every warning an error) and holds what it promises.

One build (about a minute on 2 cores: autodoc of the whole package) serves every assertion.  The gallery draws
the figure of one cheap shipped campaign run here, so the build-time figure path is exercised for real.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"

pytest.importorskip("sphinx", reason="the docs extra (pip install -e '.[docs]') builds the site")
pytest.importorskip("numpydoc", reason="the docs extra (pip install -e '.[docs]') builds the site")


@pytest.fixture(scope="module")
def site(tmp_path_factory):
    from testbed.campaign.runner import run_campaign

    tmp = tmp_path_factory.mktemp("docs")
    results = tmp / "results"
    run_campaign(ROOT / "campaigns" / "state_limit_1d.toml", results / "state_limit_1d", workers=1, report=False)
    html = tmp / "html"
    env = {**os.environ, "TESTBED_DOCS_RESULTS": str(results)}
    proc = subprocess.run([sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html",
                           "-d", str(tmp / "doctrees"), str(DOCS), str(html)],
                          capture_output=True, text=True, env=env, cwd=ROOT)
    return proc, html


def test_sphinx_build_passes_with_warnings_as_errors(site):
    proc, _ = site
    assert proc.returncode == 0, proc.stderr[-4000:]
    assert "WARNING" not in proc.stderr and "ERROR" not in proc.stderr, proc.stderr[-4000:]


@pytest.mark.parametrize("page", ["getting-started", "guide/campaigns", "block-kinds", "guide/filters",
                                  "guide/fmus", "guide/jsbsim", "verdicts", "guide/clusters",
                                  "campaign-reference", "api/index", "gallery/index"])
def test_every_page_of_the_table_of_contents_is_built(site, page):
    _, html = site
    assert (html / f"{page}.html").is_file(), page


def test_the_api_reference_documents_the_filters_with_their_equations(site):
    _, html = site
    text = (html / "api" / "generated" / "testbed.filters.filter.html").read_text()
    assert "SafetyFilter" in text and "minimize" in text


def test_the_campaign_reference_is_on_the_site(site):
    _, html = site  # docs/campaign-reference.md is checked against `testbed schema` by tests/test_cli.py
    text = (html / "campaign-reference.html").read_text()
    assert "cbf_filter" in text and "envelope_protection" in text


def test_the_gallery_has_every_shipped_campaign_with_its_claims(site):
    _, html = site
    for f in sorted((ROOT / "campaigns").glob("*.toml")):
        page = (html / "gallery" / f"{f.stem}.html").read_text()
        for c in tomllib.loads(f.read_text()).get("criteria", []):
            assert c["name"] in page, (f.stem, c["name"])


def test_a_campaign_run_before_the_build_gets_the_figure_of_its_report(site):
    _, html = site
    page = (html / "gallery" / "state_limit_1d.html").read_text()
    img = re.search(r'<img[^>]+src="([^"]*state_limit_1d\.png)"', page)
    assert img, "no figure on the gallery page of a campaign that was run"
    assert (html / "gallery" / img.group(1)).resolve().stat().st_size > 10_000
    assert "2 passed" in page
    assert "No figure in this build" in (html / "gallery" / "quickstart.html").read_text()


@pytest.mark.parametrize("page", sorted((DOCS / "guide").glob("*.md")), ids=lambda p: p.stem)
def test_the_python_examples_of_the_user_guide_run(page, tmp_path, monkeypatch):
    blocks = re.findall(r"```python\n(.*?)```", page.read_text(), re.S)
    monkeypatch.chdir(tmp_path)
    for i, code in enumerate(blocks):
        exec(compile(code, f"{page.name} example {i + 1}", "exec"), {})
