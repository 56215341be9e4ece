# SPDX-License-Identifier: Apache-2.0
"""The plant family's yardstick: the MPC's RMS over the best baseline's, per sampled plant.

For each sampled plant, track and speed, the ratio is the MPC's cross-track RMS of the true
antenna point divided by the lowest RMS of the baselines on the same plant (the same car, lags,
noise seed). :func:`summarise` gives, per track and speed (all vehicles, then each vehicle),
the median, 90th percentile (linear interpolation between samples, numpy's default) and the
worst of those ratios, with the MPC's largest cross-track error and its raw constraint
violations. Below 1 the MPC is better than every baseline on that plant.

Figures: :func:`render_ratio_figure` (the distribution: one box per track and speed, every
sample a dot, a colour per vehicle) and :func:`render_error_along_path` (cross-track error
against arc length, one line per controller: an xy plot cannot show centimetres).
"""

from __future__ import annotations

import io
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

BASELINES = ("pure_pursuit", "stanley")
ALL_VEHICLES = "all"
POINTS_PER_CHUNK = 256  # antenna points per block of the nearest-segment search


@dataclass(frozen=True)
class Ratio:
    """One sampled plant on one track at one speed: the MPC against the best baseline."""

    vehicle: str
    plant_sample: int
    plant: str  # the sample's model
    track: str
    speed: float
    mpc: str  # which MPC column (mpc, mpc_identified)
    mpc_rms_m: float
    mpc_max_m: float
    mpc_violations: int
    mpc_goal_reached: bool
    baseline: str  # the best baseline on this plant
    baseline_rms_m: float
    baseline_goal_reached: bool = True  # False: even the best baseline left the path

    @property
    def ratio(self) -> float:
        """MPC RMS / best baseline RMS (inf if a baseline was exact and the MPC not)."""
        if self.baseline_rms_m > 0.0:
            return self.mpc_rms_m / self.baseline_rms_m
        return 1.0 if self.mpc_rms_m == 0.0 else float("inf")


def ratios(records: Iterable[Mapping[str, Any]], mpc_columns: Sequence[str] = ("mpc",)
           ) -> list[Ratio]:
    """Every (sample, track, speed, MPC column) that has the MPC run and a baseline run."""
    runs: dict[tuple[str, int, str, float], dict[str, Mapping[str, Any]]] = {}
    for record in records:
        key = (str(record["vehicle"]), int(record["plant_sample"]), str(record["track"]),
               float(record["speed"]))
        runs.setdefault(key, {})[str(record["controller"])] = record
    found = []
    for (vehicle, sample, track, speed), by_controller in runs.items():
        baselines = [(by_controller[name]["cross_track_rms_m"], name) for name in BASELINES
                     if name in by_controller]
        if not baselines:
            continue
        baseline_rms, baseline = min(baselines)
        baseline_goal = bool(by_controller[baseline]["goal_reached"])
        for column in mpc_columns:
            run = by_controller.get(column)
            if run is None:
                continue
            found.append(Ratio(vehicle, sample, str(run["plant"]), track, speed, column,
                               float(run["cross_track_rms_m"]),
                               float(run["cross_track_max_m"]),
                               int(run["constraint_violations"]), bool(run["goal_reached"]),
                               baseline, float(baseline_rms), baseline_goal))
    return sorted(found, key=lambda r: (r.mpc, r.track, r.speed, r.vehicle, r.plant_sample))


def summarise(found: Sequence[Ratio], track_order: Sequence[str] = ()) -> list[dict[str, Any]]:
    """Rows per MPC column, track, speed and vehicle (``all`` first): the ratios' statistics.

    Each row: ``mpc``, ``track``, ``speed``, ``vehicle``, ``samples``, ``median``, ``p90``,
    ``worst`` (of MPC RMS / best baseline RMS), ``mpc_wins`` (samples with a ratio below 1),
    ``mpc_max_m`` (the MPC's largest cross-track error), ``violations`` (summed) and
    ``goals_missed`` (MPC runs that did not reach the goal or finish the lap) and
    ``baseline_goals_missed`` (samples whose best baseline did not: both baselines failed
    there, and the ratio says only that the MPC did better than a failure).
    """
    order = {name: i for i, name in enumerate(track_order)}
    groups: dict[tuple[str, str, float, str], list[Ratio]] = {}
    for ratio in found:
        for vehicle in (ALL_VEHICLES, ratio.vehicle):
            groups.setdefault((ratio.mpc, ratio.track, ratio.speed, vehicle), []).append(ratio)
    rows = []
    for (mpc, track, speed, vehicle), members in groups.items():
        values = np.array([m.ratio for m in members])
        rows.append({
            "mpc": mpc, "track": track, "speed": speed, "vehicle": vehicle,
            "samples": len(members),
            "median": float(np.median(values)),
            "p90": float(np.percentile(values, 90)),
            "worst": float(np.max(values)),
            "mpc_wins": int(np.sum(values < 1.0)),
            "mpc_max_m": max(m.mpc_max_m for m in members),
            "violations": sum(m.mpc_violations for m in members),
            "goals_missed": sum(not m.mpc_goal_reached for m in members),
            "baseline_goals_missed": sum(not m.baseline_goal_reached for m in members),
        })
    return sorted(rows, key=lambda r: (r["mpc"], order.get(r["track"], len(order)), r["track"],
                                       r["speed"], r["vehicle"] != ALL_VEHICLES,
                                       r["vehicle"]))


def summary_table(rows: Sequence[Mapping[str, Any]], names: Mapping[str, str] | None = None
                  ) -> str:
    """Markdown: one line per row of :func:`summarise`."""
    names = names or {}
    header = ["MPC", "track", "speed (m/s)", "vehicle", "samples", "median", "p90", "worst",
              "MPC better", "MPC max (m)", "violations", "goal missed",
              "best baseline missed goal"]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for row in rows:
        lines.append("| " + " | ".join([
            names.get(row["mpc"], row["mpc"]), row["track"], f"{row['speed']:g}",
            str(row["vehicle"]), str(row["samples"]), f"{row['median']:.2f}",
            f"{row['p90']:.2f}", f"{row['worst']:.2f}", f"{row['mpc_wins']}/{row['samples']}",
            f"{row['mpc_max_m']:.3f}", str(row["violations"]), str(row["goals_missed"]),
            str(row["baseline_goals_missed"]),
        ]) + " |")
    return "\n".join(lines) + "\n"


def along_path(path_xy: np.ndarray, points: np.ndarray, closed: bool = False
               ) -> tuple[np.ndarray, np.ndarray]:
    """Arc length (m) of the nearest path point and signed cross-track error (m, left > 0).

    ``path_xy`` (M, 2) the path, ``points`` (S, 2) the antenna; a ``closed`` path also has
    the segment from its last point to its first, and the arc length is unwrapped so a lap
    counts on from 0 (it may exceed the length). Every segment is searched (no progress
    assumed), in blocks of points.
    """
    path_xy = np.asarray(path_xy, dtype=float)[:, :2]
    points = np.asarray(points, dtype=float)[:, :2]
    if closed:
        path_xy = np.vstack((path_xy, path_xy[:1]))
    start, direction = path_xy[:-1], np.diff(path_xy, axis=0)
    lengths = np.hypot(direction[:, 0], direction[:, 1])
    keep = lengths > 0.0
    start, direction, lengths = start[keep], direction[keep], lengths[keep]
    cumulative = np.concatenate(([0.0], np.cumsum(lengths)))
    arc = np.empty(len(points))
    error = np.empty(len(points))
    for first in range(0, len(points), POINTS_PER_CHUNK):
        block = points[first:first + POINTS_PER_CHUNK]
        offset = block[:, None, :] - start[None, :, :]  # (B, K, 2)
        along = np.einsum("bkj,kj->bk", offset, direction) / lengths**2
        t = np.clip(along, 0.0, 1.0)
        gap = offset - t[..., None] * direction[None, :, :]
        distance = np.hypot(gap[..., 0], gap[..., 1])
        nearest = np.argmin(distance, axis=1)
        rows = np.arange(len(block))
        arc[first:first + len(block)] = cumulative[nearest] + t[rows, nearest] * lengths[nearest]
        cross = (direction[nearest, 0] * offset[rows, nearest, 1]
                 - direction[nearest, 1] * offset[rows, nearest, 0])
        error[first:first + len(block)] = np.copysign(distance[rows, nearest], cross)
    if closed and len(arc):
        total = cumulative[-1]
        arc = np.unwrap(arc, period=total)
        if arc[0] > 0.5 * total:
            arc -= total
    return arc, error


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(figure: Any) -> bytes:
    plt = _pyplot()
    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=100)
    plt.close(figure)
    return buffer.getvalue()


def _two_and_five(value: float, _: Any) -> str:
    """A log axis's minor label, at 2 and 5 times a power of ten only.

    Every minor tick labelled writes each over the next once the ratios span three decades.
    """
    if not value > 0.0:
        return ""
    mantissa = value / 10.0 ** math.floor(math.log10(value))
    return f"{value:g}" if min(abs(mantissa - 2.0), abs(mantissa - 5.0)) < 1e-6 else ""


def render_ratio_figure(found: Sequence[Ratio], names: Mapping[str, str] | None = None,
                        title: str = "", track_order: Sequence[str] = ()) -> bytes:
    """The distribution of the ratios as PNG bytes: a panel per MPC column.

    One box (median, quartiles, whiskers at 1.5 IQR) per track and speed, every sample a dot
    coloured by vehicle, a log scale, and lines at 1 (parity) and the targets 0.5 and 0.9.
    """
    plt = _pyplot()
    from matplotlib.ticker import FuncFormatter

    names = names or {}
    order = {name: i for i, name in enumerate(track_order)}
    columns = sorted({r.mpc for r in found})
    vehicles = sorted({r.vehicle for r in found})
    colours = {v: f"C{i}" for i, v in enumerate(vehicles)}
    rows = sorted({(r.track, r.speed) for r in found},
                  key=lambda row: (order.get(row[0], len(order)), row[0], row[1]))
    figure, axes = plt.subplots(len(columns), 1, squeeze=False, constrained_layout=True,
                                figsize=(max(6.0, 1.1 * len(rows) + 2.0), 4.2 * len(columns)))
    for panel, column in zip(axes[:, 0], columns, strict=True):
        data = [[r.ratio for r in found if r.mpc == column and (r.track, r.speed) == row]
                for row in rows]
        panel.boxplot(data, positions=range(len(rows)), widths=0.5, showfliers=False)
        spread = np.random.default_rng(0)  # fixed jitter: the same figure every time
        for position, row in enumerate(rows):
            members = [r for r in found if r.mpc == column and (r.track, r.speed) == row]
            jitter = spread.uniform(-0.15, 0.15, len(members))
            for member, dx in zip(members, jitter, strict=True):
                panel.plot(position + dx, member.ratio, "o", markersize=4, alpha=0.8,
                           color=colours[member.vehicle],
                           markeredgecolor="black" if member.plant == "mb" else "none")
        for level, style in ((1.0, "-"), (0.9, "--"), (0.5, ":")):
            panel.axhline(level, color="0.4", linestyle=style, linewidth=0.8)
        panel.set_yscale("log")
        panel.yaxis.set_major_formatter(FuncFormatter(lambda value, _: f"{value:g}"))
        panel.yaxis.set_minor_formatter(FuncFormatter(_two_and_five))
        panel.set_xticks(range(len(rows)), [f"{t}\n{s:g} m/s" for t, s in rows])
        panel.set_ylabel(f"{names.get(column, column)} RMS / best baseline RMS")
        panel.grid(True, axis="y", which="both", alpha=0.3)
        for vehicle in vehicles:
            panel.plot([], [], "o", color=colours[vehicle], label=f"vehicle {vehicle}")
        panel.plot([], [], "o", color="white", markeredgecolor="black", label="MB plant")
        panel.legend(loc="best", fontsize=8)
    if title:
        figure.suptitle(title)
    return _png(figure)


@dataclass(frozen=True)
class ErrorLine:
    """One controller's cross-track error along the path, for one panel."""

    panel: str  # the panel's title, e.g. "vehicle 2, sample 0 (st), 8 m/s"
    label: str  # the line's legend entry
    arc_m: np.ndarray  # (S,) arc length of the nearest path point
    error_m: np.ndarray  # (S,) signed cross-track error, left > 0


def render_error_along_path(lines: Sequence[ErrorLine], title: str = "") -> bytes:
    """Cross-track error (cm) against arc length (m), a panel per ``panel``; PNG bytes."""
    plt = _pyplot()
    panels = list(dict.fromkeys(line.panel for line in lines))
    figure, axes = plt.subplots(len(panels), 1, squeeze=False, constrained_layout=True,
                                figsize=(11.0, 3.2 * len(panels)))
    for panel, name in zip(axes[:, 0], panels, strict=True):
        for line in lines:
            if line.panel == name:
                panel.plot(line.arc_m, 100.0 * line.error_m, linewidth=1.0, label=line.label)
        panel.axhline(0.0, color="0.4", linewidth=0.6)
        panel.set_title(name, fontsize=10)
        panel.set_xlabel("arc length along the path (m)")
        panel.set_ylabel("cross-track error (cm, left +)")
        panel.grid(True, alpha=0.3)
        panel.legend(loc="best", fontsize=8)
    if title:
        figure.suptitle(title)
    return _png(figure)
