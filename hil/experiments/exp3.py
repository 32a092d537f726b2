"""Paper Exp. 3 (§3.2, Table 3, Figs. 10-12): the valve turned 0 -> pi/2 with §3.2's protocol (grasp under
the base's disturbance, estimate the optimum, move there along the quartic spline, turn). T0 fixed base,
T1 2-D optimum, T2 3-D optimum, T3 3-D optimum under the paper's sinusoidal disturbance; o_total of each
(the runner's executed Σ o_i, eq. (8)-(9)); for T3 the contact force, torque and position error over the
task execution (S: the turn starts, F: it ends)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from hil.experiments.metrics import relative_change
from hil.experiments.runs import RunOutput, RunSpec, events, read_positions, read_scalars, read_wrenches
from hil.system.build import GRASP_PRELOAD_M
from hil.system.metrics import max_abs_position_error, max_force, max_torque

PAPER = {"T0": 161.85, "T1": 283.47, "T2": 428.61, "T3": 391.62, "max_force_n": 2.0, "max_torque_nm": 0.2,
         "max_error_m": 0.005}  # fmt: skip

TESTS = (
    ("T0", "valve-fixed", "fixed base (benchmark)"),
    ("T1", "valve-ground", "2-D optimum (ground VMS)"),
    ("T2", "valve-uvms", "3-D optimum (UVMS)"),
    ("T3", "valve-uvms-disturbed", "3-D optimum under disturbance"),
)

QUICK_DURATION_S = 2.0
"""The smoke run's length. Full runs keep the built-in scenarios' own duration_s (12 s): T0 turns on contact
(t ≈ 0) for the scenario's task.turn_time_s (5 s); T1-T3 wait for the optimiser (2 s latency) and the
vehicle's path (arrival ≈ 5.0 s), then turn for 5 s. The report flags a turn the run cut short."""


def turn_time_s(scenario: str) -> float:
    """The scenario's task.turn_time_s: the length of the task execution, S..F (the valve's turn)."""
    from hil.scenario import load_scenario

    return float(load_scenario(scenario).task.turn_time_s)


def specs(quick: bool = False) -> list[RunSpec]:
    """The four runs (quick: T0 and T3 only, 2 s, no turn: a smoke run)."""
    chosen = [TESTS[0], TESTS[3]] if quick else list(TESTS)
    return [
        RunSpec(f"exp3-{key}", name, {"duration_s": QUICK_DURATION_S} if quick else {})
        for key, name, _ in chosen
    ]


def optimum_offset(result: dict[str, Any]) -> np.ndarray | None:
    """The optimiser's vehicle offset (world, m): the optimiser event's ``offset_world_m`` field; None if
    it did not report."""
    for e in events(result):
        if "offset_world_m" in e:
            return np.asarray(e["offset_world_m"], dtype=float)
    return None


def task_start(result: dict[str, Any]) -> float | None:
    """S: when the turn starts (the vehicle at the optimum, or first contact with a fixed base)."""
    ev = events(result)
    for text in ("vehicle at the optimum", "first contact"):
        for e in ev:
            if e["text"].startswith(text):
                return float(e["t_s"])
    return None


def analyse(runs: dict[str, RunOutput], out_dir: Path) -> tuple[dict[str, Any], str]:
    """The summary {T0..T3 (o_total), max_force_n, max_torque_nm, max_error_m (T3, S..F), ...}, the figures,
    and the report section."""
    keys = [k for k, _, _ in TESTS if f"exp3-{k}" in runs]
    s: dict[str, Any] = {}
    for k in keys:
        r = runs[f"exp3-{k}"].result
        s[k] = r["metrics"]["o_total"]
        s[f"{k}_points"] = r["metrics"]["o_points"]
        off = optimum_offset(r)
        s[f"{k}_optimum_m"] = None if off is None else off.tolist()
        s[f"{k}_max_error_run_m"] = r["metrics"]["max_abs_position_error_m"]
    for k in ("T1", "T2", "T3"):
        if s.get(k) is not None and s.get("T0"):
            s[f"{k}_gain"] = relative_change(s["T0"], s[k])
    last = "T3" if "T3" in keys else keys[-1]
    out = runs[f"exp3-{last}"]
    data = _task_data(out, turn_time_s(dict((k, n) for k, n, _ in TESTS)[last]))
    s["window"] = last
    s["max_force_n"] = data["max_force_n"]
    s["max_torque_nm"] = data["max_torque_nm"]
    s["max_error_m"] = data["max_error_m"]
    s["window_s"] = [data["S"], data["F"]]
    fig12 = out_dir / "exp3_interaction.png"
    fig10 = out_dir / "exp3_base_path.png"
    _figure_interaction(data, fig12)
    _figure_path(runs, keys, fig10)
    return s, _section(s, keys, fig12.name, fig10.name)


def _task_data(out: RunOutput, turn_s: float) -> dict[str, Any]:
    """The window S..F = S + turn_s (the turn) of the run's contact wrench and error, and their maxima."""
    t_w, w = read_wrenches(out.log, "/contact/wrench")
    t_e, e = read_scalars(out.log, "/control/error", ("x", "y", "z"))
    S = task_start(out.result)
    S = 0.0 if S is None else S
    F = min(S + turn_s, float(out.result["sim_time_s"]))
    in_w = (t_w >= S) & (t_w <= F)
    in_e = (t_e >= S) & (t_e <= F)
    return {
        "t_w": t_w, "w": w, "t_e": t_e, "e": e, "S": S, "F": F,
        "max_force_n": max_force(w[in_w]), "max_torque_nm": max_torque(w[in_w]),
        "max_error_m": max_abs_position_error(e[in_e]),
    }  # fmt: skip


def _figure_interaction(d: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for i, name in enumerate("xyz"):
        ax[0].plot(d["t_w"], d["w"][:, i], label=f"f_{name}")
        ax[1].plot(d["t_w"], d["w"][:, 3 + i], label=f"τ_{name}")
        ax[2].plot(d["t_e"], d["e"][:, i] * 1e3, label=f"e_{name}")
    ax[2].plot(d["t_e"], np.linalg.norm(d["e"], axis=1) * 1e3, "k", lw=1, label="|E|")
    ax[0].set_ylabel("force at the contact (N)")
    ax[1].set_ylabel("torque at the contact (N m)")
    ax[2].set_ylabel("contact position error (mm)")
    ax[2].set_xlabel("time (s)")
    ax[0].set_title("Exp. 3 T3: interaction wrench and contact error, valve 0 -> π/2 (cf. paper Fig. 12)")
    for a in ax:
        for x, lab in ((d["S"], "S"), (d["F"], "F")):
            a.axvline(x, color="grey", ls="--", lw=0.8)
            a.text(x, 1.0, lab, transform=a.get_xaxis_transform(), ha="center", va="bottom", fontsize=8)
        a.grid(True, alpha=0.3)
        a.legend(fontsize=7, loc="upper left", ncol=4)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _figure_path(runs: dict[str, RunOutput], keys: list[str], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    last = "T3" if "T3" in keys else keys[-1]
    t, p = read_positions(runs[f"exp3-{last}"].log, "/vehicle/pose")
    tp, pp = read_positions(runs[f"exp3-{last}"].log, "/platform/pose")
    start = p[0] if len(p) else np.zeros(3)
    fig = plt.figure(figsize=(11, 4.5))
    ax = fig.add_subplot(1, 2, 1)
    for i, name in enumerate("xyz"):
        ax.plot(t, (p[:, i] - start[i]) * 1e3, label=f"vehicle {name}")
        ax.plot(tp, (pp[:, i] - start[i]) * 1e3, ":", label=f"platform {name} (+ disturbance)")
    off = optimum_offset(runs[f"exp3-{last}"].result)
    if off is not None:
        for i in range(3):
            ax.axhline(off[i] * 1e3, color=f"C{2 * i}", lw=0.6, ls="--")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("displacement from the start (mm)")
    ax.set_title(f"{last}: the base's motion (cf. paper Fig. 10); dashed: the optimum", fontsize=9)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    radius = 0.15
    u, v = np.mgrid[0 : 2 * np.pi : 30j, 0 : np.pi : 15j]
    ax3.plot_wireframe(radius * np.cos(u) * np.sin(v), radius * np.sin(u) * np.sin(v), radius * np.cos(v),
                       color="grey", lw=0.3, alpha=0.4)  # fmt: skip
    ax3.plot(pp[:, 0] - start[0], pp[:, 1] - start[1], pp[:, 2] - start[2], lw=0.8, label=f"platform, {last}")
    for k in keys:
        o = optimum_offset(runs[f"exp3-{k}"].result)
        if o is not None:
            ax3.scatter(*o, s=30, label=f"optimum {k}")
    ax3.scatter(0, 0, 0, c="k", marker="x", label="start (nominal)")
    ax3.set_xlabel("x (m)")
    ax3.set_ylabel("y (m)")
    ax3.set_zlabel("z (m)")
    ax3.set_title("optima and the platform in the search sphere r = 0.15 m (cf. Fig. 11)", fontsize=9)
    ax3.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None else format(x, spec)


def _section(s: dict[str, Any], keys: list[str], fig12: str, fig10: str) -> str:
    rows = []
    for k, name, what in TESTS:
        if k not in keys:
            continue
        gain = s.get(f"{k}_gain")
        paper_gain = "" if k == "T0" else f" ({100 * relative_change(PAPER['T0'], PAPER[k]):+.0f} %)"
        opt = s.get(f"{k}_optimum_m")
        rows.append(
            f"| {k} | `{name}` | {what} | {_fmt(s[k])}{'' if gain is None else f' ({100 * gain:+.0f} %)'} | "
            f"{PAPER[k]}{paper_gain} | {'-' if opt is None else np.round(opt, 3).tolist()} |"
        )
    w = s["window"]
    return "\n".join(
        [
            "## Exp. 3: valve turning 0 -> π/2 (paper Table 3, Figs. 10-12)",
            "",
            "o_total = Σ o_i (eq. (8)) over the 19 trajectory points of the executed turn. T0 and T1 run on "
            'the omnidirectional ground vehicle (the scenarios\' vehicle.kind = "ground").',
            "",
            "| test | scenario | base | o_total ours (vs T0) | paper (vs T0) | optimum offset (m, world) |",
            "|---|---|---|---|---|---|",
            *rows,
            *(
                [f"**Turn incomplete** (fewer than 19 points reached) in: {', '.join(short)}.", ""]
                if (short := [k for k in keys if s.get(f"{k}_points", 0) < 19])
                else []
            ),
            "",
            f"During {w}'s task execution (S = {s['window_s'][0]:.2f} s to F = {s['window_s'][1]:.2f} s):",
            "",
            "| | ours | paper |",
            "|---|---|---|",
            f"| max \\|f\\| at the contact | {s['max_force_n']:.2f} N | < 2 N |",
            f"| max \\|τ\\| at the contact | {s['max_torque_nm']:.3f} N m | < 0.2 N m |",
            f"| max \\|E\\| at the contact | {1e3 * s['max_error_m']:.2f} mm | 5 mm |",
            "",
            f"Whole-run max |E| (grasp, move and turn): {1e3 * s[f'{w}_max_error_run_m']:.2f} mm (the grasp "
            f"starts with the tcp pressed {1e3 * GRASP_PRELOAD_M:.1f} mm past the contact, the first "
            "contact; the admittance relieves it within a second).",
            "",
            f"![Exp. 3 interaction]({fig12})",
            "",
            f"![Exp. 3 base path]({fig10})",
            "",
        ]
    )
