"""Static figures of a campaign for papers: ``testbed report DIR --figures`` (PNG and SVG through matplotlib).

The figures are those of report.html (:mod:`testbed.campaign.report` builds one set of figure descriptions; this
module draws them with matplotlib instead of plotly): the time histories, the filtered/unfiltered comparisons, the
envelope maps, the flight paths and the Monte Carlo distributions, envelopes and scatters.  They are written to
``DIR/figures/<name>.<format>``.  matplotlib is the ``figures`` extra: ``pip install testbed[figures]``.
"""

from __future__ import annotations

import re
from pathlib import Path

from testbed.core.errors import ConfigurationError

#: figure names (prefixes of the report's figure ids) that are exported: every overview figure, not the per-run
#: drill-downs
EXPORTED = ("hist", "twin", "map", "path", "mch", "mcs", "env")
_DASH = {"solid": "-", "dash": "--", "dot": ":", "dashdot": "-.", "longdash": (0, (8, 3))}
_HATCH = {"/": "///", "\\": "\\\\\\", "x": "xxx", "-": "---", "|": "|||", "+": "+++", ".": "..."}


def _k(axis_name: str | None) -> int:
    m = re.match(r"^[xy](\d*)", axis_name or "x")
    return int(m.group(1)) if m and m.group(1) else 1


def render(spec: dict, arrays: dict, path_stem: Path, formats=("png", "svg")) -> list[Path]:
    """Draw one figure description of the report (a plotly figure dict) with matplotlib and save it."""
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    import numpy as np

    def arr(v):
        v = arrays[v[1:]] if isinstance(v, str) and v.startswith("@") else v
        return np.array([np.nan if x is None else x for x in v], dtype=float) if isinstance(v, list) else v

    layout = spec["layout"]
    meta = layout.get("meta", {})
    rows, cols, kind = meta.get("rows", 1), meta.get("cols", 1), meta.get("kind", "2d")
    height_in = max(2.6, layout.get("height", 400) / 110)
    fig = plt.figure(figsize=(10 if cols == 1 else min(16, 4.2 * cols), height_in))
    axes = {}
    if kind == "3d":
        axes[1] = fig.add_subplot(1, 1, 1, projection="3d")
    else:
        share = None
        for k in range(1, rows * cols + 1):
            xa = layout.get("xaxis" if k == 1 else f"xaxis{k}", {})
            ax = fig.add_subplot(rows, cols, k, sharex=share if xa.get("matches") else None)
            if k == 1 and cols == 1:
                share = ax
            axes[k] = ax
    prev: dict[int, tuple] = {}
    hists: dict[int, list] = {}
    for tr in spec["data"]:
        k = _k(tr.get("xaxis"))
        ax = axes.get(k, axes[1])
        t = tr.get("type", "scatter")
        line = tr.get("line", {})
        colour = line.get("color") or tr.get("marker", {}).get("color")
        label = tr.get("name") if tr.get("showlegend", True) and tr.get("name") else None
        if t in ("scatter", "scattergl"):
            x, y = arr(tr["x"]), arr(tr["y"])
            fill = tr.get("fill")
            if fill == "tonexty" and k in prev:
                px, py = prev[k]
                pat = tr.get("fillpattern", {}).get("shape")
                n = min(len(px), len(x))
                ax.fill_between(x[:n], py[:n], y[:n], color=_mpl_colour(tr.get("fillcolor")), linewidth=0,
                                hatch=_HATCH.get(pat) if pat else None, label=label)
            elif fill == "tozeroy":
                ax.fill_between(x, np.nanmin(y) if len(y) else 0, y, color=_mpl_colour(tr.get("fillcolor")),
                                linewidth=0.8, label=label)
            elif "markers" in tr.get("mode", "lines"):
                ax.scatter(x, y, s=8, color=colour, label=label)
            elif line.get("width", 1) > 0:
                ax.plot(x, y, color=colour, linestyle=_DASH.get(line.get("dash", "solid"), "-"),
                        linewidth=min(2.0, line.get("width", 1.5)), label=label,
                        drawstyle="steps-post" if line.get("shape") == "hv" else "default")
            prev[k] = (x, y)
        elif t == "histogram":
            hists.setdefault(k, []).append((arr(tr["x"]), colour, label, tr.get("nbinsx", 20)))
        elif t == "heatmap":
            z = np.array([[np.nan if v is None else v for v in row] for row in tr["z"]], float)
            xs, ys = list(tr["x"]), list(tr["y"])
            im = ax.imshow(z, origin="lower", aspect="auto", cmap="viridis")
            ax.set_xticks(range(len(xs)), [f"{v:g}" for v in xs])
            ax.set_yticks(range(len(ys)), [f"{v:g}" for v in ys])
            for i, row in enumerate(tr.get("text", [])):
                for j, s in enumerate(row):
                    if s:
                        ax.text(j, i, s, ha="center", va="center", fontsize=8, color="white")
            fig.colorbar(im, ax=ax, label=tr.get("colorbar", {}).get("title", {}).get("text", "").strip())
        elif t == "scatter3d":
            ax.plot(arr(tr["x"]), arr(tr["y"]), arr(tr["z"]), color=colour, label=label,
                    linestyle=_DASH.get(line.get("dash", "solid"), "-"))
        elif t == "surface":
            ax.plot_surface(arr_2d(tr["x"], arr), arr_2d(tr["y"], arr), arr_2d(tr["z"], arr), color="#a8906a",
                            alpha=0.5, linewidth=0)
    for k, hs in hists.items():
        xs = [h[0] for h in hs]
        allx = np.concatenate(xs)
        bins = np.histogram_bin_edges(allx[np.isfinite(allx)], bins=max(h[3] for h in hs))
        axes[k].hist(xs, bins=bins, stacked=True, color=[h[1] for h in hs], label=[h[2] for h in hs])
    for sh in layout.get("shapes", []):
        _shape(axes, sh)
    for k, ax in axes.items():
        if kind == "3d":
            sc = layout.get("scene", {})
            ax.set_xlabel(sc.get("xaxis", {}).get("title", {}).get("text", ""))
            ax.set_ylabel(sc.get("yaxis", {}).get("title", {}).get("text", ""))
            ax.set_zlabel(sc.get("zaxis", {}).get("title", {}).get("text", ""))
            continue
        xa = layout.get("xaxis" if k == 1 else f"xaxis{k}", {})
        ya = layout.get("yaxis" if k == 1 else f"yaxis{k}", {})
        ax.set_xlabel(xa.get("title", {}).get("text", ""))
        ax.set_ylabel(ya.get("title", {}).get("text", ""), fontsize=8)
        if "range" in ya:
            ax.set_ylim(*ya["range"])
        if "tickvals" in ya:
            ax.set_yticks(ya["tickvals"], ya.get("ticktext", ya["tickvals"]))
        ax.grid(True, alpha=0.3)
    handles, labels = axes[1].get_legend_handles_labels()
    if labels:
        shown = dict(zip(labels, handles))
        if len(shown) <= 14:
            axes[1].legend(shown.values(), shown.keys(), fontsize=7, loc="best")
    import html

    fig.suptitle(html.unescape(layout.get("title", {}).get("text", "")), fontsize=11)
    fig.tight_layout()
    out = []
    for f in formats:
        p = path_stem.with_suffix("." + f)
        fig.savefig(p, dpi=150)
        out.append(p)
    plt.close(fig)
    return out


def arr_2d(v, arr):
    import numpy as np

    return np.array([arr(r) for r in v], float)


def _mpl_colour(c: str | None):
    if not c:
        return None
    m = re.match(r"rgba?\((\d+),\s*(\d+),\s*(\d+)(?:,\s*([\d.]+))?\)", c)
    if m:
        r, g, b = (int(m.group(i)) / 255 for i in (1, 2, 3))
        return (r, g, b, float(m.group(4)) if m.group(4) else 1.0)
    return c


def _shape(axes: dict, sh: dict) -> None:
    xref, yref = sh.get("xref", "x"), sh.get("yref", "y")
    k = _k(yref if "domain" in xref else xref)
    ax = axes.get(k)
    if ax is None or not hasattr(ax, "axhline"):
        return
    line = sh.get("line", {})
    if sh["type"] == "line":
        style = dict(color=line.get("color", "k"), linestyle=_DASH.get(line.get("dash", "solid"), "-"), linewidth=1)
        if "domain" in xref:
            ax.axhline(sh["y0"], **style)
        elif "domain" in yref:
            ax.axvline(sh["x0"], **style)
    elif sh["type"] == "rect":
        c = _mpl_colour(sh.get("fillcolor"))
        if "domain" in xref:
            ax.axhspan(sh["y0"], sh["y1"], color=c, linewidth=0)
        elif "domain" in yref:
            ax.axvspan(sh["x0"], sh["x1"], color=c, linewidth=0)


def write_figures(out_dir: str | Path, formats=("png", "svg"), campaign=None) -> list[Path]:
    """Write the report's overview figures of a results folder to ``out_dir/figures/`` (PNG and SVG).

    Returns the written paths.  Raises :class:`ConfigurationError` when the folder is not a results folder or
    matplotlib is not installed (the ``figures`` extra).
    """
    try:
        import matplotlib  # noqa: F401
    except ImportError:  # pragma: no cover - the extra is in the test environment
        raise ConfigurationError("static figures need matplotlib: pip install 'testbed[figures]'") from None
    from testbed.campaign.report import build_report, load_model, load_records

    out_dir = Path(out_dir)
    info, records = load_records(out_dir)
    model = load_model(info, campaign)
    rep, _ = build_report(out_dir, info, model, records)
    target = out_dir / "figures"
    target.mkdir(exist_ok=True)
    written = []
    for fid, spec in rep.figs.items():
        if fid.startswith(EXPORTED) and not fid.startswith("run"):
            import html

            title = html.unescape(spec["layout"].get("title", {}).get("text", ""))
            slug = re.sub(r"[^A-Za-z0-9]+", "_", title).strip("_").lower()[:60]
            written += render(spec, rep.store.arrays, target / f"{fid}_{slug}", formats)
    return written
