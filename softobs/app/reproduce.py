"""``make reproduce``: the paper's evaluation from scratch, and what softobs adds.

    python -m softobs.app.reproduce [-o build/reproduce] [--simulate] [--quick]

1. the operating-point tables and the poses (the paper's Fig. 2);
2. the logs: the shipped ``data/*.csv.gz`` (``--simulate`` makes them anew from
   ``configs/scenarios``; ``--quick`` simulates shortened versions, for CI);
3. the observer on each log: the paper's settings (configs/observer-paper.yaml) on its
   noise-free LPV cases 1-3, the defaults (configs/observer.yaml) on the nonlinear logs;
4. a report per run (Figs. 3-6 and more);
5. the comparison the paper lacks: frozen vs linearized vs nonlinear Theta on
   contact.yaml and ramp_free.yaml, one figure and one table;
6. ``index.html`` linking everything; its path is the last line printed.
"""

from __future__ import annotations

import dataclasses
import functools
import html
import json
import sys
import time
from pathlib import Path

import click
import numpy as np

from softobs.app.pipeline import run_log
from softobs.atomic import atomic_write_text, write_csv
from softobs.config.parse import load_observer_config, load_robot_config
from softobs.model.dynamics import Model
from softobs.model.tables import compute_tables
from softobs.observe.observer import run_observer
from softobs.report.plots import new_figure, save_figure
from softobs.resources import shipped
from softobs.sim.scenario import load_scenario, run_scenario

RUNS = (("case1", "observer-paper.yaml"), ("case2", "observer-paper.yaml"),
        ("case3", "observer-paper.yaml"), ("contact", "observer.yaml"),
        ("ramp_free", "observer.yaml"), ("experiment", "observer.yaml"))
MODELS = ("frozen", "linearized", "nonlinear")


def _log_path(out: Path, name: str, simulate: bool, quick: bool, model, tables) -> Path:
    if not simulate and not quick:
        return shipped("data", f"{name}.csv.gz")
    scen = load_scenario(shipped("scenarios", f"{name}.yaml"))
    if quick:                            # CI: the same scenario, at most 4 s long
        scen = dataclasses.replace(scen, duration=min(scen.duration, 4.0 if name != "contact"
                                                      else 5.0))
    path = out / "logs" / f"{name}.csv.gz"
    write_csv(path, run_scenario(scen, model, tables))
    return path


def _echo_warning(name: str, msg: str) -> None:
    """Pass a log's warnings on to the terminal (progress stages are not shown)."""
    if msg.startswith("Warning"):
        click.echo(f"{name}: {msg}", err=True)


def comparison(out: Path, model, tables, cfg, logs) -> list[dict]:
    """Frozen vs linearized vs nonlinear Theta on contact and ramp_free: table + figure."""
    coords = model.coord_names
    contact = logs["contact"]
    tt_c = np.column_stack([contact.truth[f"true_tau_{c}"] for c in coords])
    steady = (contact.time >= 2.5) & (contact.time < min(4.0, contact.time[-1]))
    ref = float(np.sqrt(np.mean(tt_c[steady] ** 2)))
    rows = []
    fig = new_figure((7.0, 5.6))
    axes = fig.subplots(2, 1, sharex=False)
    show = int(np.argmax(np.abs(tt_c[steady]).mean(axis=0)))
    for name, lg in (("contact", contact), ("ramp_free", logs["ramp_free"])):
        tt = np.column_stack([lg.truth[f"true_tau_{c}"] for c in coords])
        sel = steady if name == "contact" else lg.time >= 1.0
        ax = axes[0 if name == "contact" else 1]
        ax.plot(lg.time, tt[:, show], color="k", lw=2.0, label="truth")
        for m, color in zip(MODELS, ("tab:red", "tab:orange", "tab:blue"), strict=True):
            e = run_observer(model, tables, dataclasses.replace(cfg, model=m), lg.time,
                             lg.pressure, lg.markers)
            err = float(np.sqrt(np.mean((e.tau - tt)[sel] ** 2)))
            rows.append({"log": name, "model": m, "rms_error_nm": err,
                         "percent_of_contact_rms": 100 * err / ref})
            ax.plot(lg.time, e.tau[:, show], color=color, lw=1.0, label=f"{m}")
        ax.set_ylabel(f"tau_{coords[show]} [N m]")
        ax.set_title("contact.yaml: 1 N on disc 3, 2-4 s" if name == "contact"
                     else "ramp_free.yaml: pressure ramp, no contact", fontsize=10)
        ax.grid(alpha=0.3)
    axes[1].set_xlabel("time [s]")
    # one legend below the panels, off the data
    h, lab = axes[0].get_legend_handles_labels()
    fig.legend(h, lab, loc="outside lower center", fontsize=8, ncols=4, frameon=False)
    (out / "comparison").mkdir(parents=True, exist_ok=True)
    save_figure(fig, [out / "comparison" / f"models.{ext}" for ext in ("png", "pdf")], dpi=150)
    import pandas as pd

    write_csv(out / "comparison" / "models.csv", pd.DataFrame(rows))
    return rows


def _index(out: Path, runs: list[dict], rows: list[dict]) -> Path:
    items = "\n".join(
        f"<tr><td>{html.escape(r['name'])}</td><td>{html.escape(r['config'])}</td>"
        f"<td><a href='{html.escape(r['report'])}'>report</a></td>"
        f"<td>{r['marker_mm']:.3f}</td><td>{r['tau_rmse']}</td></tr>" for r in runs)
    comp = "\n".join(f"<tr><td>{r['log']}</td><td>{r['model']}</td>"
                     f"<td>{r['rms_error_nm']:.2e}</td><td>{r['percent_of_contact_rms']:.1f}"
                     f"</td></tr>" for r in rows)
    text = f"""<!doctype html><html><head><meta charset="utf-8">
<title>softobs: the paper's evaluation, reproduced</title>
<style>body{{font-family:sans-serif;max-width:60em;margin:2em auto}}
table{{border-collapse:collapse}}td,th{{border:1px solid #ccc;padding:.3em .6em}}</style>
</head><body><h1>softobs: the paper's evaluation, reproduced</h1>
<p>Poses at rest and at the operating points (the paper's Fig. 2):</p>
<img src="poses.png" width="560">
<h2>Runs</h2><table><tr><th>log</th><th>observer config</th><th>report</th>
<th>marker residual RMS after 1 s [mm]</th><th>tau RMSE after 1 s [N m]</th></tr>{items}
</table>
<h2>What the paper lacks: the model of Theta</h2>
<p>RMS torque error in the steady contact (contact.yaml, 2.5-4 s) and RMS false torque
in free motion (ramp_free.yaml, after 1 s), as a percentage of the contact's RMS torque.
The frozen model of the paper cannot see a sustained contact.</p>
<table><tr><th>log</th><th>model</th><th>RMS error [N m]</th><th>% of contact RMS</th></tr>
{comp}</table><img src="comparison/models.png" width="640">
</body></html>
"""
    atomic_write_text(out / "index.html", text)
    return out / "index.html"


@click.command()
@click.option("-o", "--output", default="build/reproduce", show_default=True)
@click.option("--simulate", is_flag=True, help="Simulate the logs anew instead of data/.")
@click.option("--quick", is_flag=True, help="Shortened scenarios (CI).")
def main(output, simulate, quick):
    """Reproduce the paper's Figs. 2-6 and the model comparison into OUTPUT."""
    from softobs.report.page import build_report
    from softobs.report.plots import plot_poses

    tic = time.perf_counter()
    out = Path(output).resolve()
    rcfg = load_robot_config(shipped("configs", "robot.yaml"))
    model = Model.from_config(rcfg)
    cfgs = {n: load_observer_config(shipped("configs", n)) for n in ("observer.yaml",
                                                                   "observer-paper.yaml")}
    base = cfgs["observer.yaml"]
    tables = compute_tables(model, base.operating_points_pa, robot_yaml=rcfg.text,
                            observer_yaml=base.text)
    out.mkdir(parents=True, exist_ok=True)
    tables.save(out / "tables.npz")
    plot_poses(model, tables, out / "poses.png")
    click.echo(f"tables and poses: {out / 'tables.npz'}, {out / 'poses.png'}")
    runs, logs = [], {}
    for name, cfg_name in RUNS:
        path = _log_path(out, name, simulate, quick, model, tables)
        cfg = cfgs[cfg_name]
        res_dir = out / name
        run = run_log(str(path), res_dir, rcfg=rcfg, ocfg=cfg, model=model, tables=tables,
                      force=True, tables_note="computed by softobs.app.reproduce",
                      command="python -m softobs.app.reproduce " + " ".join(sys.argv[1:]),
                      configs={"robot_yaml": rcfg.text, "observer_yaml": cfg.text},
                      progress=functools.partial(_echo_warning, name))
        lg, summary = run.log, run.summary
        logs[name] = lg
        index = build_report(str(res_dir), str(res_dir / "report"), force=True,
                             index_href="../../index.html")
        # the same start-up skip as the marker residual next to it
        tau = summary.get("errors_vs_truth", {}).get("tau", {}).get("rmse_after_1s")
        runs.append({"name": name, "config": cfg_name,
                     "report": str(Path(index).relative_to(out)),
                     "marker_mm": 1e3 * summary["marker_residual_rms_after_1s_m"],
                     "tau_rmse": f"{tau:.2e}" if tau is not None else "-"})
        click.echo(f"{name}: {res_dir} ({cfg_name})")
    rows = comparison(out, model, tables, base, logs)
    atomic_write_text(out / "comparison" / "models.json", json.dumps(rows, indent=2) + "\n")
    index = _index(out, runs, rows)
    click.echo(f"done in {time.perf_counter() - tic:.0f} s")
    click.echo(str(index))


if __name__ == "__main__":
    main()
