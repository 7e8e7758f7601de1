"""report.md and the PNG plots of a study's rows (issue 13).

Rates carry Wilson score 95 % intervals (:func:`wilson_interval`); figures of a row that did not
produce them (a failed run, a push-free condition's synchrony ratio) are left out of the medians
and counted as missing.
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from coreach.exceptions import InvalidInputError

__all__ = ["cells", "wilson_interval", "write_report", "METRICS"]

METRICS: dict[str, tuple[str, float, str]] = {
    "arrival_spread_s": ("median arrival spread", 1000.0, "ms"),
    "sync_ratio": ("median synchrony ratio (push)", 1.0, "-"),
    "alignment": ("median alignment", 1.0, "-"),
    "gamma_at_intercept": ("median gamma at the interception", 1.0, "-"),
    "min_arm_distance_m": ("median min arm distance", 100.0, "cm"),
    "max_position_error_m": ("median worst position error at the interception", 1000.0, "mm"),
}
"""Row column -> (title, scale, unit) of the report's tables."""

_Z95 = 1.959963984540054


def wilson_interval(successes: int, n: int, z: float = _Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial rate (95 % by default).

    Raises:
        InvalidInputError: ``n < 1`` or ``successes`` outside ``[0, n]``.
    """
    if n < 1:
        raise InvalidInputError("n", n, "at least one trial")
    if not 0 <= successes <= n:
        raise InvalidInputError("successes", successes, f"an integer in [0, {n}]")
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return max(0.0, centre - half), min(1.0, centre + half)


def _median(values: Sequence[Any]) -> float | None:
    v = [float(x) for x in values if x is not None and math.isfinite(float(x))]
    return float(np.median(v)) if v else None


def cells(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """One summary per (scenario, condition, method): ``n``, ``success_rate``, ``ci95``,
    ``errors`` and the medians of the report's metrics (``median_<metric>``, plus the
    issue's names ``median_arrival_spread_s``, ``median_sync_ratio``, ``median_alignment``,
    ``median_min_arm_distance_m``)."""
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in rows:
        groups[(r["scenario"], r["condition"], r["method"])].append(r)
    out = []
    for (scenario, condition, method), rs in sorted(groups.items()):
        n = len(rs)
        k = sum(bool(r["success"]) for r in rs)
        lo, hi = wilson_interval(k, n)
        cell: dict[str, Any] = {
            "method": method, "condition": condition, "scenario": scenario, "n": n,
            "success_rate": k / n, "ci95": [lo, hi], "errors": sum(r.get("error") is not None for r in rs),
            "limit_violations": sum(int(r.get("joint_limit_violations") or 0) > 0 for r in rs),
            "contacts": sum(int(r.get("arm_arm_contacts") or 0) > 0 for r in rs),
        }
        for metric in METRICS:
            cell[f"median_{metric}"] = _median([r.get(metric) for r in rs])
        out.append(cell)
    return out


def _fmt(v: float | None, scale: float) -> str:
    return "-" if v is None else f"{v * scale:.3g}"


def _table(cs: list[dict[str, Any]], scenario: str, methods: list[str], conditions: list[str], cell_text) -> list[str]:
    index = {(c["condition"], c["method"]): c for c in cs if c["scenario"] == scenario}
    conds = [c for c in conditions if any((c, m) in index for m in methods)]
    lines = ["| method | " + " | ".join(conds) + " |", "|---|" + "---|" * len(conds)]
    for m in methods:
        lines.append(f"| {m} | " + " | ".join(cell_text(index.get((c, m))) for c in conds) + " |")
    return lines


def _plots(rows: list[dict[str, Any]], cs: list[dict[str, Any]], out: Path, methods: list[str], conditions: list[str]) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    for scenario in sorted({c["scenario"] for c in cs}):
        index = {(c["condition"], c["method"]): c for c in cs if c["scenario"] == scenario}
        conds = [c for c in conditions if any((c, m) in index for m in methods)]
        fig, ax = plt.subplots(figsize=(max(5.0, 1.6 + 1.4 * len(conds)), 4.2))
        width = 0.8 / len(methods)
        for i, m in enumerate(methods):
            x = np.arange(len(conds)) + (i - (len(methods) - 1) / 2) * width
            rate = [index[(c, m)]["success_rate"] if (c, m) in index else np.nan for c in conds]
            lo = [index[(c, m)]["ci95"][0] if (c, m) in index else np.nan for c in conds]
            hi = [index[(c, m)]["ci95"][1] if (c, m) in index else np.nan for c in conds]
            err = np.clip(np.array([np.subtract(rate, lo), np.subtract(hi, rate)]), 0.0, None)
            ax.bar(x, rate, width, yerr=err, capsize=2, label=m)
        ax.set_xticks(np.arange(len(conds)), conds)
        ax.set_ylim(0, 1.05)
        ax.set_ylabel("success rate (95 % Wilson)")
        ax.set_title(f"{scenario}: success by condition and method")
        # Below the axes: inside, it would hide the bars of the first condition.
        ax.legend(fontsize=7, ncol=min(len(methods), 5), loc="upper center", bbox_to_anchor=(0.5, -0.12))
        fig.tight_layout()
        path = out / f"success_{scenario}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        files.append(path)
        for metric, (title, scale, unit) in METRICS.items():
            if metric in ("gamma_at_intercept", "max_position_error_m"):
                continue
            groups, labels = [], []
            for c in conds:
                for m in methods:
                    v = [r[metric] * scale for r in rows if r["scenario"] == scenario and r["condition"] == c
                         and r["method"] == m and r.get(metric) is not None]
                    if v:
                        groups.append(v)
                        labels.append(f"{c}\n{m}")
            if not groups:
                continue
            fig, ax = plt.subplots(figsize=(max(4.0, 0.55 * len(groups)), 3.8))
            ax.boxplot(groups, showfliers=True)
            ax.set_xticks(np.arange(1, len(groups) + 1), labels, rotation=90, fontsize=6)
            ax.set_ylabel(f"{metric} [{unit}]")
            ax.set_title(f"{scenario}: {title.replace('median ', '')}")
            fig.tight_layout()
            path = out / f"{metric}_{scenario}.png"
            fig.savefig(path, dpi=110)
            plt.close(fig)
            files.append(path)
    return files


def write_report(rows: list[dict[str, Any]], out: str | Path, title: str = "study") -> list[Path]:
    """Write ``OUT/report.md`` (a table per metric and scenario) and the PNG plots; returns the
    files written."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cs = cells(rows)
    methods = list(dict.fromkeys(r["method"] for r in rows))
    conditions = list(dict.fromkeys(r["condition"] for r in rows))
    lines = [f"# {title}", "", f"{len(rows)} runs. Success rates with Wilson 95 % intervals; medians over the runs "
             "that produced the figure.", ""]
    for scenario in sorted({c["scenario"] for c in cs}):
        lines += [f"## {scenario}", "", "### success rate [95 % interval] (n)", ""]
        lines += _table(cs, scenario, methods, conditions, lambda c: "-" if c is None else
                        f"{c['success_rate']:.2f} [{c['ci95'][0]:.2f}, {c['ci95'][1]:.2f}] ({c['n']})")
        lines.append("")
        for metric, (name, scale, unit) in METRICS.items():
            lines += [f"### {name} [{unit}]", ""]
            lines += _table(cs, scenario, methods, conditions, lambda c, m=metric, s=scale: "-" if c is None else _fmt(c[f"median_{m}"], s))
            lines.append("")
        lines += ["### runs with an error / a joint-limit violation / an arm-arm contact", ""]
        lines += _table(cs, scenario, methods, conditions, lambda c: "-" if c is None else
                        f"{c['errors']} / {c['limit_violations']} / {c['contacts']}")
        lines.append("")
    files = _plots(rows, cs, out, methods, conditions)
    lines += ["## plots", ""] + [f"![{f.stem}]({f.name})" for f in files] + [""]
    md = out / "report.md"
    md.write_text("\n".join(lines))
    return [md, *files]
