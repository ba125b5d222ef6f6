"""``hydrarc-sweep report``: what an engineer looks at in a sweep table (matplotlib, Agg).

Per scenario (``<scenario>_<what>.png``):

* ``cdf`` -- per controller the empirical CDF of max |e1| and of the RMS error (log axis; a
  sample that blew up counts as +inf: its CDF stays below 1);
* ``stable`` -- per controller the stable fraction, the rest split by the reason
  (:class:`~hydrarc.sim.sweep.definition.StabilityCriterion`);
* ``error_vs_parameters`` -- max |e1| against each swept parameter: median and p95 per bin
  (8 equal bins, or each value of a parameter with at most 8);
* ``stable_vs_parameters`` -- the stable fraction against each swept parameter, per bin;
* ``stability_map`` -- per controller the stable fraction over two parameters, binned (default
  the first two swept numeric parameters, ``--map A,B``).

``summary.md`` (and ``summary.json``): per scenario and controller the sample count, the stable
fraction, median and p95 of max |e1| and of the RMS error over *all* samples (unstable ones
included), and the ratios to the baseline: of the medians, of the p95s, and the median of the
paired per-sample ratios (the same plant for both) with the share of samples where the
controller's max |e1| is below the baseline's.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from collections.abc import Sequence

import numpy as np

from ..plots import STYLE
from .definition import PARAMETERS

__all__ = ["summarize_table", "write_report", "summary_markdown", "REASONS"]

REASONS = ("lost", "not-settled", "current-lockup", "nan", "error")
_REASON_COLOURS = {"lost": "tab:red", "not-settled": "tab:orange", "current-lockup": "tab:purple",
                   "nan": "tab:gray", "error": "black"}
_ORDER = ("arcd", "arcs", "drc", "baseline", "iarc")


def _label(c: str) -> str:
    return str(STYLE.get(c, {}).get("label", c))


def _style(c: str) -> dict:
    s = dict(STYLE.get(c, {}))
    s.pop("label", None)
    return s


def _inf(v: np.ndarray) -> np.ndarray:
    return np.where(np.isfinite(v), v, np.inf)


def _q(v: np.ndarray, q: float) -> float:
    """Quantile picking a sample value (no interpolation: an inf stays an inf)."""
    if len(v) == 0:
        return math.nan
    return float(np.quantile(_inf(v), q, method="inverted_cdf"))


def _groups(rows: Sequence[dict]) -> dict[str, dict[str, list[dict]]]:
    out: dict[str, dict[str, list[dict]]] = {}
    for r in rows:
        out.setdefault(r["scenario"], {}).setdefault(r["controller"], []).append(r)
    for sc in out.values():
        for lst in sc.values():
            lst.sort(key=lambda r: r["sample"])
    return out


def _controllers(groups: dict[str, list[dict]]) -> list[str]:
    return [c for c in _ORDER if c in groups] + sorted(c for c in groups if c not in _ORDER)


def _reason(r: dict) -> str:
    reason = r["unstable_reason"]
    return "error" if reason.startswith("error") else reason


def summarize_table(rows: Sequence[dict], reference: str = "baseline") -> list[dict]:
    """One record per (scenario, controller): counts, stable fraction, quantiles, ratios to
    ``reference`` (None where it was not run)."""
    out = []
    for sc, groups in _groups(rows).items():
        ref = {r["sample"]: r for r in groups.get(reference, [])}
        ref_stats = None
        if ref:
            ref_e = np.array([r["max_abs_error_m"] for r in ref.values()])
            ref_rms = np.array([r["rms_error_m"] for r in ref.values()])
            ref_stats = (_q(ref_e, 0.5), _q(ref_e, 0.95), _q(ref_rms, 0.5), _q(ref_rms, 0.95))
        for c in _controllers(groups):
            lst = groups[c]
            e = np.array([r["max_abs_error_m"] for r in lst])
            rms = np.array([r["rms_error_m"] for r in lst])
            reasons = {k: sum(1 for r in lst if _reason(r) == k) for k in REASONS}
            rec = {
                "scenario": sc, "controller": c, "samples": len(lst),
                "stable": sum(1 for r in lst if r["stable"]),
                "stable_fraction": sum(1 for r in lst if r["stable"]) / len(lst),
                "unstable_by_reason": {k: v for k, v in reasons.items() if v},
                "max_abs_error_p50_m": _q(e, 0.5), "max_abs_error_p95_m": _q(e, 0.95),
                "rms_error_p50_m": _q(rms, 0.5), "rms_error_p95_m": _q(rms, 0.95),
                "ratio_max_p50": None, "ratio_max_p95": None, "ratio_rms_p50": None, "ratio_rms_p95": None,
                "paired_ratio_max_p50": None, "paired_better_fraction": None, "paired_samples": 0,
                "law_current_max_a": _finite_max(r.get("max_abs_law_current_a", math.nan) for r in lst),
                "final_ripple_max_a": _finite_max(r.get("final_current_ripple_a", math.nan) for r in lst),
            }
            if "alarms" in lst[0]:
                rec["condition"] = _condition_summary(lst)
            if ref_stats is not None:
                mine = (_q(e, 0.5), _q(e, 0.95), _q(rms, 0.5), _q(rms, 0.95))
                for name, mv, rv in zip(("ratio_max_p50", "ratio_max_p95", "ratio_rms_p50", "ratio_rms_p95"),
                                        mine, ref_stats, strict=True):
                    rec[name] = _ratio(mv, rv)
                pairs = [(r["max_abs_error_m"], ref[r["sample"]]["max_abs_error_m"]) for r in lst if r["sample"] in ref]
                if pairs:
                    ea = _inf(np.array([p[0] for p in pairs]))
                    eb = _inf(np.array([p[1] for p in pairs]))
                    with np.errstate(invalid="ignore", divide="ignore"):
                        ratios = np.where(np.isinf(ea) & np.isinf(eb), 1.0, ea / eb)
                    rec["paired_ratio_max_p50"] = _q(ratios, 0.5)
                    rec["paired_better_fraction"] = float(np.mean(ea < eb))
                    rec["paired_samples"] = len(pairs)
            out.append(rec)
    return out


def _condition_summary(rows: Sequence[dict]) -> dict:
    """The condition columns of one (scenario, controller) group: the alarms (all false: the
    plant does not change), the commissioning, the estimator's errors (median and largest)."""
    out: dict = {"alarms": int(sum(r["alarms"] for r in rows)),
                 "samples_with_alarms": sum(1 for r in rows if r["alarms"]),
                 "alarm_samples": [r["sample"] for r in rows if r["alarms"]][:20],
                 "baseline_complete": sum(1 for r in rows if r["baseline_complete_s"] == r["baseline_complete_s"])}
    for c in ("bulk_modulus_max_valid_error", "leakage_max_valid_error", "mass_max_valid_error",
              "friction_max_valid_error_n", "bulk_modulus_baseline_error", "leakage_baseline_error",
              "mass_baseline_error", "friction_baseline_error_n"):
        v = np.array([r[c] for r in rows], dtype=float)
        v = v[np.isfinite(v)]
        out[c] = {"p50": float(np.median(v)), "max": float(np.max(v))} if v.size else None
    return out


def _finite_max(values) -> float | None:  # noqa: ANN001
    v = [x for x in values if x == x]
    return max(v) if v else None


def _ratio(a: float, b: float) -> float | None:
    if math.isinf(a) and math.isinf(b):
        return None
    if b == 0.0 or math.isnan(a) or math.isnan(b):
        return None
    return a / b


def _fmt(v: float | None, spec: str = ".3g") -> str:
    if v is None:
        return "-"
    if math.isinf(v):
        return "inf"
    return format(v, spec)


def summary_markdown(summary: list[dict], reference: str = "baseline") -> str:
    """The short markdown table of :func:`summarize_table`'s records (errors in um)."""
    lines = [
        f"| scenario | controller | N | stable | max \\|e1\\| p50 um | p95 um | RMS p50 um | p95 um "
        f"| / {reference}: max p50 | max p95 | RMS p50 | RMS p95 | paired max p50 | better |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in summary:
        um = lambda v: _fmt(None if v is None else v * 1e6)  # noqa: E731
        is_ref = r["controller"] == reference
        ratio = (lambda v: "-") if is_ref else (lambda v: _fmt(v, ".2f"))  # noqa: E731
        better = "-" if is_ref or r["paired_better_fraction"] is None else f"{100 * r['paired_better_fraction']:.0f} %"
        lines.append(
            f"| {r['scenario']} | {_label(r['controller'])} | {r['samples']} | {100 * r['stable_fraction']:.1f} % "
            f"| {um(r['max_abs_error_p50_m'])} | {um(r['max_abs_error_p95_m'])} | {um(r['rms_error_p50_m'])} "
            f"| {um(r['rms_error_p95_m'])} | {ratio(r['ratio_max_p50'])} | {ratio(r['ratio_max_p95'])} "
            f"| {ratio(r['ratio_rms_p50'])} | {ratio(r['ratio_rms_p95'])} | {ratio(r['paired_ratio_max_p50'])} "
            f"| {better} |")
    peaks = [r for r in summary if r.get("law_current_max_a") is not None]
    if peaks:
        lines.append("")
        lines.append("Largest current the law computed before the saturation / largest current ripple over a "
                     "final second (RMS of (u[k] - 2 u[k-1] + u[k-2])/4), over the samples: " + "; ".join(
                         f"{r['scenario']} {_label(r['controller'])}: {_fmt(r['law_current_max_a'])} A / "
                         f"{_fmt(None if r['final_ripple_max_a'] is None else r['final_ripple_max_a'] * 1e3)} mA"
                         for r in peaks) + ".")
    for r in summary:
        c = r.get("condition")
        if c is None:
            continue

        def pm(key: str, scale: float = 100.0, unit: str = " %", c: dict = c) -> str:
            v = c[key]
            return "-" if v is None else f"{_fmt(v['p50'] * scale)} / {_fmt(v['max'] * scale)}{unit}"

        lines.append("")
        lines.append(
            f"Condition monitoring, {r['scenario']} {_label(r['controller'])}: **{c['alarms']} alarms** on "
            f"{c['samples_with_alarms']} of {r['samples']} samples"
            + (f" ({', '.join(map(str, c['alarm_samples']))})" if c["alarm_samples"] else "")
            + f"; baseline complete on {c['baseline_complete']}. Estimator error against the truth, median / max over "
            f"the samples -- of the baseline: bulk modulus {pm('bulk_modulus_baseline_error')}, leakage "
            f"{pm('leakage_baseline_error')}, mass {pm('mass_baseline_error')}, friction "
            f"{pm('friction_baseline_error_n', 1.0, ' N')}; largest of a valid estimate while monitoring: bulk modulus "
            f"{pm('bulk_modulus_max_valid_error')}, leakage {pm('leakage_max_valid_error')}, mass "
            f"{pm('mass_max_valid_error')}, friction {pm('friction_max_valid_error_n', 1.0, ' N')}.")
    unstable = [r for r in summary if r["unstable_by_reason"]]
    if unstable:
        lines.append("")
        lines.append("Unstable samples by reason: " + "; ".join(
            f"{r['scenario']} {_label(r['controller'])}: "
            + ", ".join(f"{k} {v}" for k, v in r["unstable_by_reason"].items())
            for r in unstable) + ".")
    return "\n".join(lines) + "\n"


def _plt():
    try:
        import matplotlib
    except ImportError:
        raise RuntimeError("the report needs matplotlib (pip install 'hydrarc[sweep]')") from None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def numeric_parameters(rows: Sequence[dict]) -> list[str]:
    """The swept numeric parameters of a table (columns with more than one value)."""
    if not rows:
        return []
    out = []
    for name, p in PARAMETERS.items():
        if name in rows[0] and not p.categorical and len({r[name] for r in rows}) > 1:
            out.append(name)
    return out


def _cdf(plt, sc: str, groups: dict[str, list[dict]], outdir: Path) -> Path:
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6), squeeze=False)
    for ax, col, title in ((axes[0][0], "max_abs_error_m", "max |e1|"), (axes[0][1], "rms_error_m", "RMS e1")):
        for c in _controllers(groups):
            v = np.sort(_inf(np.array([r[col] for r in groups[c]])))
            y = np.arange(1, len(v) + 1) / len(v)
            ax.step(v * 1e6, y, where="post", label=_label(c), **_style(c))
        ax.set_xscale("log")
        ax.set_xlabel(f"{title} [um]")
        ax.set_ylabel("fraction of samples")
        ax.set_ylim(0.0, 1.02)
        ax.grid(True, which="both", alpha=0.3)
        ax.set_title(f"{sc}: CDF of {title}", fontsize=10)
    axes[0][0].legend(fontsize=8, loc="lower right")
    return _save(plt, fig, outdir / f"{sc}_cdf.png")


def _stable(plt, sc: str, groups: dict[str, list[dict]], outdir: Path) -> Path:
    ctrls = _controllers(groups)
    fig, ax = plt.subplots(figsize=(5.6, 3.4))
    x = np.arange(len(ctrls))
    bottom = np.zeros(len(ctrls))
    frac = np.array([sum(1 for r in groups[c] if r["stable"]) / len(groups[c]) for c in ctrls])
    ax.bar(x, frac, color="tab:green", label="stable")
    bottom += frac
    for reason in REASONS:
        f = np.array([sum(1 for r in groups[c] if _reason(r) == reason) / len(groups[c]) for c in ctrls])
        if f.any():
            ax.bar(x, f, bottom=bottom, color=_REASON_COLOURS[reason], label=reason)
            bottom += f
    for xi, fi in zip(x, frac, strict=True):
        ax.text(xi, min(fi, 0.92) + 0.02, f"{100 * fi:.1f} %", ha="center", fontsize=8)
    ax.set_xticks(x, [_label(c) for c in ctrls])
    ax.set_ylim(0.0, 1.0)
    ax.set_ylabel("fraction of samples")
    ax.set_title(f"{sc}: stable fraction", fontsize=10)
    ax.legend(fontsize=7, loc="lower left")
    return _save(plt, fig, outdir / f"{sc}_stable.png")


def _binned(x: np.ndarray, n: int = 8) -> tuple[np.ndarray, np.ndarray]:
    """(bin index per value, bin centres): the distinct values if at most ``n``, else ``n``
    equal-width bins over the range."""
    u = np.unique(x)
    if len(u) <= n:
        return np.searchsorted(u, x), u
    edges = np.linspace(u[0], u[-1], n + 1)
    return np.clip(np.digitize(x, edges) - 1, 0, n - 1), 0.5 * (edges[:-1] + edges[1:])


def _vs_parameters(plt, sc: str, groups: dict[str, list[dict]], params: list[str], outdir: Path,
                   what: str) -> Path | None:
    """``what`` = "error": median (thick) and p95 (thin) of max |e1| per bin; "stable": the
    stable fraction per bin."""
    if not params:
        return None
    ncol = min(3, len(params))
    nrow = math.ceil(len(params) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.5 * ncol, 2.7 * nrow), squeeze=False)
    for i, name in enumerate(params):
        ax = axes[i // ncol][i % ncol]
        for c in _controllers(groups):
            lst = groups[c]
            x = np.array([r[name] for r in lst])
            idx, centres = _binned(x)
            style = _style(c)
            if what == "error":
                e = _inf(np.array([r["max_abs_error_m"] for r in lst])) * 1e6
                med = [_q(e[idx == b], 0.5) if np.any(idx == b) else np.nan for b in range(len(centres))]
                p95 = [_q(e[idx == b], 0.95) if np.any(idx == b) else np.nan for b in range(len(centres))]
                ax.plot(centres, med, label=_label(c), **style)
                ax.plot(centres, p95, color=style.get("color"), linestyle=style.get("linestyle"), linewidth=0.6,
                        alpha=0.6)
            else:
                ok = np.array([r["stable"] for r in lst], dtype=float)
                frac = [ok[idx == b].mean() if np.any(idx == b) else np.nan for b in range(len(centres))]
                ax.plot(centres, frac, label=_label(c), marker="o", markersize=2.5, **style)
        p = PARAMETERS[name]
        ax.set_xlabel(f"{name} [{p.unit}]" if p.unit not in ("", "-") else name, fontsize=8)
        if what == "error":
            ax.set_yscale("log")
            ax.set_ylabel("max |e1| [um]", fontsize=8)
        else:
            ax.set_ylim(-0.03, 1.03)
            ax.set_ylabel("stable fraction", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(True, which="both", alpha=0.3)
    for j in range(len(params), nrow * ncol):
        axes[j // ncol][j % ncol].axis("off")
    axes[0][0].legend(fontsize=7)
    if what == "error":
        fig.suptitle(f"{sc}: max |e1| against each parameter, median (thick) and p95 (thin) per bin", fontsize=10)
        return _save(plt, fig, outdir / f"{sc}_error_vs_parameters.png")
    fig.suptitle(f"{sc}: stable fraction against each parameter, per bin", fontsize=10)
    return _save(plt, fig, outdir / f"{sc}_stable_vs_parameters.png")


def _bins(values: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """(bin index per value, edges): the distinct values if few, else ``n`` equal bins."""
    u = np.unique(values)
    if len(u) <= n:
        idx = np.searchsorted(u, values)
        half = 0.5 * (np.min(np.diff(u)) if len(u) > 1 else 1.0)
        return idx, np.append(u - half, u[-1] + half)
    edges = np.linspace(values.min(), values.max(), n + 1)
    return np.clip(np.digitize(values, edges) - 1, 0, n - 1), edges


def _stability_map(plt, sc: str, groups: dict[str, list[dict]], pair: tuple[str, str], outdir: Path,
                   bins: int = 8) -> Path:
    a, b = pair
    ctrls = _controllers(groups)
    fig, axes = plt.subplots(1, len(ctrls), figsize=(2.6 * len(ctrls) + 1.0, 3.0), squeeze=False,
                             sharey=True, layout="constrained")
    allx = np.array([r[a] for c in ctrls for r in groups[c]])
    ally = np.array([r[b] for c in ctrls for r in groups[c]])
    _ix, xe = _bins(allx, bins)
    _iy, ye = _bins(ally, bins)
    im = None
    for ax, c in zip(axes[0], ctrls, strict=True):
        lst = groups[c]
        x = np.array([r[a] for r in lst])
        y = np.array([r[b] for r in lst])
        ok = np.array([r["stable"] for r in lst], dtype=float)
        ix = np.clip(np.searchsorted(xe, x, side="right") - 1, 0, len(xe) - 2)
        iy = np.clip(np.searchsorted(ye, y, side="right") - 1, 0, len(ye) - 2)
        count = np.zeros((len(ye) - 1, len(xe) - 1))
        good = np.zeros_like(count)
        np.add.at(count, (iy, ix), 1.0)
        np.add.at(good, (iy, ix), ok)
        with np.errstate(invalid="ignore"):
            frac = np.where(count > 0, good / count, np.nan)
        im = ax.pcolormesh(xe, ye, frac, cmap="RdYlGn", vmin=0.0, vmax=1.0, shading="flat")
        ax.set_title(f"{_label(c)}", fontsize=9)
        ax.set_xlabel(a, fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0][0].set_ylabel(b, fontsize=8)
    if im is not None:
        fig.colorbar(im, ax=list(axes[0]), label="stable fraction", shrink=0.9, pad=0.01)
    fig.suptitle(f"{sc}: stable fraction over {a} x {b} (white: no sample)", fontsize=10)
    fig.savefig(outdir / f"{sc}_stability_map.png", dpi=90)
    plt.close(fig)
    return outdir / f"{sc}_stability_map.png"


def write_report(rows: Sequence[dict], outdir: str | Path, *, stability_map: tuple[str, str] | None = None,
                 reference: str = "baseline") -> list[Path]:
    """Write the figures, ``summary.md`` and ``summary.json`` into ``outdir``; returns the paths.

    ``stability_map``: the two parameters of the map (default: the first two swept numeric ones;
    no map with fewer than two). Raises ValueError for a parameter the table does not sweep.
    """
    out = Path(outdir)
    out.mkdir(parents=True, exist_ok=True)
    params = numeric_parameters(rows)
    if stability_map is not None:
        for p in stability_map:
            if p not in params:
                raise ValueError(f"--map {p}: not a swept numeric parameter of this table "
                                 f"(swept: {', '.join(params) or 'none'})")
        pair: tuple[str, str] | None = stability_map
    else:
        pair = (params[0], params[1]) if len(params) >= 2 else None
    summary = summarize_table(rows, reference)
    paths = []
    md = out / "summary.md"
    md.write_text(summary_markdown(summary, reference), encoding="utf-8")
    paths.append(md)
    js = out / "summary.json"
    js.write_text(json.dumps(summary, indent=1, allow_nan=True) + "\n", encoding="utf-8")
    paths.append(js)
    if not rows:
        return paths
    plt = _plt()
    for sc, groups in _groups(rows).items():
        paths.append(_cdf(plt, sc, groups, out))
        paths.append(_stable(plt, sc, groups, out))
        for what in ("error", "stable"):
            fig_path = _vs_parameters(plt, sc, groups, params, out, what)
            if fig_path is not None:
                paths.append(fig_path)
        if pair is not None:
            paths.append(_stability_map(plt, sc, groups, pair, out))
    return paths
