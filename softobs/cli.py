"""The ``softobs`` command line: a thin click layer over the Python API.

Domain errors (:class:`softobs.errors.SoftobsError`) become one ``Error: ...`` line and
exit status 1 here and only here; click's own usage errors exit with 2.
"""

from __future__ import annotations

import dataclasses
import os
import shlex
import sys
import time
from pathlib import Path

import click
import numpy as np

from softobs import __version__
from softobs.errors import ConfigError, DataError, SoftobsError
from softobs.resources import resolve
from softobs.units import PSI

DEFAULT_ROBOT = "configs/robot.yaml"
DEFAULT_OBSERVER = "configs/observer.yaml"
DEFAULT_TABLES = "build/tables.npz"


class _Command(click.Command):
    """A command whose usage, output paths and thread count are checked before it runs.

    ``usage``: a callable of the command's parameters (a dict) that raises
    ``click.UsageError`` for combinations of options the command refuses; with click's
    own checks, these usage errors (exit status 2) come before the thread count's.
    """

    def __init__(self, *args, usage=None, **kwargs):
        super().__init__(*args, **kwargs)
        self.usage = usage

    def invoke(self, ctx):
        from softobs.parallel import threads_set

        for key in ("output", "plot_path"):
            value = ctx.params.get(key)
            if isinstance(value, str) and not value.strip():
                opt = "-o/--output" if key == "output" else "--plot"
                raise click.BadParameter("an empty name is not a path; give a file or "
                                         "folder name", ctx=ctx, param_hint=f"'{opt}'")
        if self.usage is not None:
            try:
                self.usage(ctx.params)
            except click.UsageError as exc:      # with the command's usage, as click's own
                if exc.ctx is None:
                    exc.ctx, exc.cmd = ctx, ctx.command
                raise
        threads_set()               # a bad SOFTOBS_NUM_THREADS stops any command at once
        return super().invoke(ctx)


#: ``softobs --help`` lists the commands in the order of the workflow
WORKFLOW = ("info", "precompute", "simulate", "estimate", "report", "calibrate", "tune",
            "benchmark")


class _Group(click.Group):
    """Turns every SoftobsError raised by a command into a ClickException."""

    command_class = _Command

    def list_commands(self, ctx):
        names = list(self.commands)
        return [n for n in WORKFLOW if n in names] + sorted(n for n in names
                                                           if n not in WORKFLOW)

    def format_commands(self, ctx, formatter):
        """Write the commands with their whole one-line summaries (click cuts them at 45)."""
        rows = []
        for name in self.list_commands(ctx):
            cmd = self.get_command(ctx, name)
            if cmd is None or cmd.hidden:
                continue
            rows.append((name, cmd.get_short_help_str(limit=200)))
        if rows:
            with formatter.section("Commands"):
                formatter.write_dl(rows)

    def invoke(self, ctx):
        from softobs import interrupts

        try:
            with interrupts.handled():
                return super().invoke(ctx)
        except KeyboardInterrupt as exc:       # Ctrl-C, kill, hang-up: clean-up has run
            click.echo("Aborted!", err=True)
            ctx.exit(interrupts.exit_status(exc))
        except SoftobsError as exc:
            raise click.ClickException(str(exc)) from None
        except OSError as exc:          # unwritable output folder, disk full, ...
            where = exc.filename or "output"
            raise click.ClickException(f"{where}: {exc.strerror or exc}") from None


def _say(msg: str, quiet: bool = False) -> None:
    if not quiet:
        click.echo(msg, err=True)


def refuse_existing(path, force: bool, what: str = "output", folder: bool = False) -> None:
    """Apply the one overwrite rule: an existing output needs --force.

    With --force the writer replaces it atomically; an empty folder counts as absent. For
    a `folder` output, a file in its place is left to the writer's own error.
    """
    p = Path(path)
    if force or not os.path.lexists(p):
        return
    if p.is_dir() and not any(p.iterdir()):
        return
    if folder and not p.is_dir():
        return
    raise DataError(f"{path}: {what} exists; pass --force to replace it or choose another -o")


class _Progress:
    """A progress bar on stderr when it is a terminal (and not --quiet)."""

    def __init__(self, label: str, total: float, quiet: bool):
        self.on = not quiet and sys.stderr.isatty()
        self.total = total
        self.done = 0.0
        self.bar = click.progressbar(length=1000, label=label, file=sys.stderr) \
            if self.on else None

    def __enter__(self):
        if self.bar is not None:
            self.bar.__enter__()
        return self

    def update(self, done, total=None):
        if self.bar is None:
            return
        total = self.total if total is None else total
        target = int(1000 * min(done / total, 1.0)) if total else 1000
        self.bar.update(target - self.bar.pos)

    def say(self, msg: str, quiet: bool = False) -> None:
        """Print a message on its own line above the bar (which is redrawn)."""
        if quiet:
            return
        if self.bar is None:
            click.echo(msg, err=True)
            return
        click.echo("\r\x1b[K" + msg, err=True)
        self.bar.render_progress()

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.__exit__(*exc)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="softobs")
def main():
    """States and contact torques of a fabric-reinforced inflatable soft robot.

    The disc-thread model, operating-point tables of the switched LPV system and the
    switched sliding-mode observer of Bui & Schultz (see docs/).
    """


# --------------------------------------------------------------------------- loading
def _load_robot(path):
    from softobs.config.parse import load_robot_config
    from softobs.model.dynamics import Model

    cfg = load_robot_config(resolve(path))
    return cfg, Model.from_config(cfg)


def _flat(d, prefix=""):
    out = {}
    if isinstance(d, dict):
        for k, v in d.items():
            out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(d, list):
        for i, v in enumerate(d):
            out.update(_flat(v, f"{prefix}[{i}]"))
    else:
        out[prefix] = d
    return out


def config_diff(text_a: str, text_b: str) -> list[str]:
    """Key paths whose values differ between two YAML texts."""
    from softobs.config.schema import parse_yaml  # bounded: no alias bombs

    a = _flat(parse_yaml(text_a, "the tables' robot_yaml") or {})
    b = _flat(parse_yaml(text_b, "the robot config") or {})
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))


def _tables_for(model, rcfg, ocfg, bar):
    """compute_tables with the configs' names in any failure message."""
    from softobs.errors import ComputationError, LimitError
    from softobs.model.tables import compute_tables

    try:
        return compute_tables(model, ocfg.operating_points_pa, step=ocfg.pressure_step_pa,
                              tol=ocfg.tolerance, max_iter=ocfg.max_iterations,
                              robot_yaml=rcfg.text, observer_yaml=ocfg.text,
                              progress=bar.update)
    except ComputationError as exc:
        raise ComputationError(f"{ocfg.source} (observer.operating_points) with "
                               f"{rcfg.source}: {exc}") from None
    except LimitError as exc:
        raise LimitError(f"{ocfg.source}: {exc}") from None


def _given(ctx, name) -> bool:
    """Whether option ``name`` was given on the command line (not its default)."""
    return ctx.get_parameter_source(name) == click.core.ParameterSource.COMMANDLINE


def resolve_tables(ctx, robot, observer, tables_path, quiet):
    """Configs, model and tables for a run: from a tables file or computed in memory.

    With ``tables_path``, the robot and observer texts stored in the tables are used
    unless ``--robot`` / ``--observer`` are given on the command line; a given robot must
    equal the stored one and a given observer's operating points must match the tables'.
    """
    from softobs.config.parse import load_observer_config, parse_robot_config
    from softobs.model.tables import OperatingTables

    robot_given = _given(ctx, "robot")
    if tables_path:
        tables = OperatingTables.load(tables_path)
        if robot_given:
            rcfg, model = _load_robot(robot)
            diff = config_diff(tables.robot_yaml, rcfg.text)
            if diff:
                raise DataError(f"{tables_path}: the tables were computed for another robot "
                                f"config than {robot} (keys differ: {', '.join(diff[:6])}); "
                                f"rerun 'softobs precompute --robot {robot}'")
            robot_from = robot
        else:
            from softobs.model.dynamics import Model

            rcfg = parse_robot_config(tables.robot_yaml, f"{tables_path} (robot_yaml)")
            model = Model.from_config(rcfg)
            robot_from = "the tables"
        if _given(ctx, "observer") or not tables.observer_yaml.strip():
            # an explicit observer config (or tables that carry none): its operating
            # points must be the tables'
            ocfg = load_observer_config(resolve(observer))
            if len(ocfg.operating_points_pa) != tables.n_points or not np.allclose(
                    ocfg.operating_points_pa, tables.pressures, rtol=1e-12, atol=1e-9):
                raise DataError(f"{tables_path}: the tables' operating points "
                                f"({', '.join(f'{p / PSI:g}' for p in tables.pressures)} psi)"
                                f" differ from observer.operating_points in {ocfg.source}; "
                                f"rerun 'softobs precompute'")
            observer_from = observer
        else:
            from softobs.config.parse import parse_observer_config

            ocfg = parse_observer_config(tables.observer_yaml,
                                         f"{tables_path} (observer_yaml)")
            observer_from = "the tables"
        from softobs.model.tables import check_tables_match

        check_tables_match(tables, model, tables_path)
        note = f"read from {tables_path} (robot: {robot_from}, observer: {observer_from})"
        _say(f"tables: {note}", quiet)
    else:
        rcfg, model = _load_robot(robot)
        ocfg = load_observer_config(resolve(observer))
        with _Progress("precompute", len(ocfg.operating_points_pa), quiet) as bar:
            tables = _tables_for(model, rcfg, ocfg, bar)
        note = "computed in memory (no --tables given)"
        _say(f"tables: {note}", quiet)
    ocfg.check_against(rcfg)
    return rcfg, ocfg, model, tables, note


def _check_folders(paths, force: bool, keep=()) -> None:
    """Refuse existing results folders before any work.

    Without --force any existing folder is refused; with it, one softobs did not write or
    one that holds a file of ``keep`` (the run's inputs).
    """
    from softobs.atomic import ResultsFolder

    for path in paths:
        ResultsFolder(path, force=force, keep=keep).check()


def _check_outputs(*paths) -> None:
    """Refuse unwritable output files (pairs of path, option) before the work starts."""
    from softobs.atomic import check_writable

    for path, what in paths:
        if path:
            check_writable(path, what)


# --------------------------------------------------------------------------- info
@main.command(epilog="""\b
Example:
  softobs info --robot configs/robot.yaml""")
@click.option("--robot", default=DEFAULT_ROBOT, show_default=True, help="Robot config (YAML).")
def info(robot):
    """Print a summary of the robot: discs, springs, markers, rest pose, conditioning."""
    cfg, model = _load_robot(robot)
    q = model.rest
    M = model.mass_matrix(q)
    _, C1 = model.marker_jacobian(q)
    R, o = model.frames(q)
    lines = [f"robot {cfg.name} ({robot})",
             f"  discs {model.n_discs}, threads {model.n_threads}, coordinates {model.n}",
             "  thread lengths (m): " + ", ".join(f"{x:g}" for x in model.lengths),
             "  disc masses (kg):   " + ", ".join(f"{x:g}" for x in model.mass),
             "  disc radii (m):     " + ", ".join(f"{x:g}" for x in model.radius),
             f"  wall springs: {len(model.spring_k)} ({len(model.spring_k) // model.n_threads}"
             f" per pair), stiffness {np.unique(model.spring_k).tolist()} N/m, damping "
             f"{np.unique(model.spring_c).tolist()} N s/m",
             f"  joint stiffness {np.unique(model.joint_stiffness).tolist()} N m/rad, mass "
             f"damping {model.mass_damping:g} 1/s, pressure area {model.pressure_area:.4g} m^2",
             "  markers: " + ", ".join(f"{m} (disc {d + 1})" for m, d in
                                       zip(model.marker_names, model.marker_disc, strict=True)),
             "  rest pose (disc origin in the root frame, m; tip normal angle from z_1):"]
    for i in range(model.n_discs):
        ang = np.degrees(np.arccos(np.clip(R[i, 2, 2], -1, 1)))
        lines.append(f"    disc {i + 1}: ({o[i, 0]: .4f}, {o[i, 1]: .4f}, {o[i, 2]: .4f})  "
                     f"normal {ang:6.1f} deg")
    w = np.linalg.eigvalsh(M)
    lines += [f"  at rest: cond(M) = {np.linalg.cond(M):.3g} (eigenvalues {w[0]:.2e} .. "
              f"{w[-1]:.2e} kg m^2), cond(C1) = {np.linalg.cond(C1):.3g}, rank(C1) = "
              f"{np.linalg.matrix_rank(C1)} of {model.n}"]
    click.echo("\n".join(lines))


# --------------------------------------------------------------------------- precompute
@main.command(epilog="""\b
Example:
  softobs precompute -o build/tables.npz --plot build/poses.png""")
@click.option("--robot", default=DEFAULT_ROBOT, show_default=True, help="Robot config.")
@click.option("--observer", default=DEFAULT_OBSERVER, show_default=True,
              help="Observer config (operating points).")
@click.option("-o", "--output", default=DEFAULT_TABLES, show_default=True,
              help="Tables file (.npz).")
@click.option("--plot", "plot_path", default=None, help="Also draw the poses to this PNG.")
@click.option("--force", is_flag=True, help="Replace an existing tables file.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def precompute(robot, observer, output, plot_path, force, quiet):
    """Equilibria and matrices at every operating pressure (the switched LPV system)."""
    from softobs.config.parse import load_observer_config

    refuse_existing(output, force, "tables file")
    if plot_path:
        refuse_existing(plot_path, force, "plot")

    rcfg, model = _load_robot(robot)
    ocfg = load_observer_config(resolve(observer))
    ocfg.check_against(rcfg)
    _check_outputs((output, "-o"), (plot_path, "--plot"))   # before any work (issue 13)
    tic = time.perf_counter()
    with _Progress("precompute", len(ocfg.operating_points_pa), quiet) as bar:
        tables = _tables_for(model, rcfg, ocfg, bar)
    Path(output).parent.mkdir(parents=True, exist_ok=True)
    tables.save(output)
    head = (f"{'point':>5} {'psi':>6} {'residual':>9} {'tip x':>8} {'tip y':>8} {'tip z':>8} "
            f"{'angle':>6} {'cond M':>8} {'cond C1':>8} {'smin C1':>8} {'f min':>6} "
            f"{'f max':>6}")
    click.echo(head)
    click.echo(f"{'':>5} {'':>6} {'N m':>9} {'m':>8} {'m':>8} {'m':>8} {'deg':>6} {'':>8} "
               f"{'':>8} {'m/rad':>8} {'Hz':>6} {'Hz':>6}")
    for r in tables.summary_rows():
        click.echo(f"{r['point']:>5} {r['psi']:>6.3g} {r['residual']:>9.1e} {r['tip_x']:>8.4f} "
                   f"{r['tip_y']:>8.4f} {r['tip_z']:>8.4f} {r['tip_angle']:>6.1f} "
                   f"{r['cond_M']:>8.2e} {r['cond_C1']:>8.1f} {r['smin_C1']:>8.2e} "
                   f"{r['f_min']:>6.2f} {r['f_max']:>6.0f}")
    if plot_path:
        from softobs.report.plots import plot_poses

        plot_poses(model, tables, plot_path)
        _say(f"poses drawn to {plot_path}", quiet)
    _say(f"wrote {output} ({tables.n_points} operating points, "
         f"{time.perf_counter() - tic:.2f} s)", quiet)


# --------------------------------------------------------------------------- simulate
@main.command(epilog="""\b
Example:
  softobs simulate configs/scenarios/contact.yaml -o build/logs/contact.csv.gz""")
@click.argument("scenario", type=click.Path(dir_okay=False))
@click.option("--robot", default=DEFAULT_ROBOT, show_default=True, help="Robot config.")
@click.option("--observer", default=DEFAULT_OBSERVER, show_default=True,
              help="Observer config: the operating points of an LPV truth.")
@click.option("--tables", "tables_path", default=None,
              help="Operating-point tables for an LPV truth (else computed in memory).")
@click.option("-o", "--output", default=None,
              help="Log file (.csv or .csv.gz); default build/logs/<scenario>.csv.gz.")
@click.option("--force", is_flag=True, help="Replace an existing log file.")
@click.option("--quiet", is_flag=True, help="No progress bar or messages.")
def simulate(scenario, robot, observer, tables_path, output, force, quiet):
    """Simulate a scenario and write a log with ground-truth columns."""
    from softobs.atomic import write_csv
    from softobs.sim.scenario import load_scenario, run_scenario

    scen = load_scenario(resolve(scenario))
    if output is None:          # a name from data never leaves build/logs (issue 13)
        from softobs.atomic import safe_name

        output = os.path.join("build", "logs", f"{safe_name(scen.name, 'scenario')}.csv.gz")
    refuse_existing(output, force, "log file")          # the path that is written
    _check_outputs((output, "-o"))
    ctx = click.get_current_context()
    if scen.truth == "lpv":
        _, _, model, tables, _ = resolve_tables(ctx, robot, observer, tables_path, quiet)
    else:
        _, model = _load_robot(robot)
        tables = None
    tic = time.perf_counter()
    with _Progress(f"simulate {scen.name}", scen.duration, quiet) as bar:
        df = run_scenario(scen, model, tables, progress=bar.update)
    write_csv(output, df)
    _say(f"wrote {output} ({len(df)} samples, {scen.duration:g} s, {scen.truth} truth, "
         f"{time.perf_counter() - tic:.1f} s)", quiet)


# --------------------------------------------------------------------------- estimate
def _estimate_usage(params) -> None:
    """Refuse the combinations of estimate's options it cannot run (exit status 2)."""
    if params.get("pressure_path") and len(params["logs"]) > 1:
        raise click.UsageError("--pressure goes with a single log")
    result_folders(params["logs"], params.get("output"))     # no two logs on one folder
    if params.get("compress") and params.get("parquet"):
        raise click.UsageError("--compress and --parquet exclude each other")
    if params.get("dask_address") and params.get("jobs", 1) != 1:
        raise click.UsageError("--jobs and --dask exclude each other (the scheduler's "
                               "workers are the processes)")


@main.command(usage=_estimate_usage, epilog="""\b
Examples:
  softobs estimate data/contact.csv.gz --tables build/tables.npz
  softobs estimate run1.csv run2.csv -o build/estimate --compress""")
@click.argument("logs", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--pressure", "pressure_path", default=None,
              help="Separate pressure file (time, pressure), interpolated onto the log.")
@click.option("--hold-pressure", is_flag=True,
              help="Hold the pressure file's end values instead of refusing to extrapolate.")
@click.option("--tables", "tables_path", default=None, help="Operating-point tables (.npz).")
@click.option("--robot", default=DEFAULT_ROBOT, show_default=True, help="Robot config.")
@click.option("--observer", default=DEFAULT_OBSERVER, show_default=True,
              help="Observer config.")
@click.option("--model", "model_name", type=click.Choice(["frozen", "linearized", "nonlinear"]),
              default=None, help="Override observer.model.")
@click.option("--measurement", type=click.Choice(["linear", "nonlinear"]), default=None,
              help="Override observer.measurement.")
@click.option("--method", type=click.Choice(["smo", "momentum", "ekf", "inversion", "rts"]),
              default="smo", show_default=True,
              help="Estimator: the sliding-mode observer, a generalized momentum observer, "
                   "an EKF, offline inversion or the offline RTS smoother (docs/benchmark.md).")
@click.option("--pressure-unit", type=click.Choice(["psi", "kPa", "Pa"]), default="psi",
              show_default=True, help="Unit of the log's pressure column.")
@click.option("--marker-unit", type=click.Choice(["m", "cm", "mm"]), default=None,
              help="Unit of the marker columns [default: m, or the unit an export declares].")
@click.option("--format", "fmt", type=click.Choice(["auto", "softobs", "motive", "vicon", "c3d"]),
              default="auto", show_default=True,
              help="Log layout: softobs CSV, OptiTrack Motive CSV, Vicon Nexus CSV or C3D.")
@click.option("--marker-map", default=None, type=click.Path(dir_okay=False),
              help="YAML {markers: {m1: 'Subject:Label', ...}} naming the export's labels.")
@click.option("-o", "--output", default=None,
              help="Results folder (several logs: one sub-folder each); "
                   "default build/estimate/<log name>.")
@click.option("--force", is_flag=True, help="Replace an existing results folder.")
@click.option("--forces", "per_sample_forces", is_flag=True,
              help="Add the identified contact force per sample to estimates.csv.")
@click.option("--markers-frame", type=click.Choice(["root", "tracker"]), default="root",
              show_default=True,
              help="Frame of markers.csv: the root disc's, or the tracker's (base markers).")
@click.option("--force-residual", is_flag=True,
              help="Write even when the marker residual exceeds what the noise allows.")
@click.option("--compress", is_flag=True,
              help="Write the tables gzip-compressed (estimates.csv.gz, ...).")
@click.option("--parquet", is_flag=True,
              help="Write the tables as parquet (needs pyarrow: softobs[parquet]).")
@click.option("--contacts", "contacts", type=click.Choice(["structured", "none"]), default=None,
              help="Override observer.contact.estimator: structured (default: tau_* from the "
                   "contacts found offline) or none (the observer's torque, as before).")
@click.option("--quiet", is_flag=True,
              help="No progress bar or messages (warnings are still shown).")
@click.option("--jobs", type=click.IntRange(min=0), default=1, show_default=True,
              help="Run the logs in this many processes (0: one per core this process "
                   "may use, within its CPU affinity and quota).")
@click.option("--dask", "dask_address", default=None, metavar="ADDRESS",
              help="Send the logs to this dask.distributed scheduler (workers read the logs "
                   "and write the results on a shared file system; pip install "
                   "'softobs[dask]').")
def estimate(logs, pressure_path, hold_pressure, tables_path, robot, observer, model_name,
             measurement, method, pressure_unit, marker_unit, fmt, marker_map, output, force,
             per_sample_forces, markers_frame, force_residual, compress, parquet, quiet,
             jobs, dask_address, contacts=None):
    """Run the observer over marker logs and write one results folder per log."""
    from softobs.io.readers import check_inputs, input_files

    outs = result_folders(logs, output)        # their names are checked (_estimate_usage)
    table_format = "parquet" if parquet else "csv.gz" if compress else "csv"
    # --force replaces only what softobs wrote, and never a folder with an input in it
    _check_folders(outs, force, keep=input_files(
        logs, marker_map=marker_map, pressure_path=pressure_path, tables_path=tables_path,
        configs=(resolve(robot), resolve(observer))))
    if not dask_address:                 # dask's workers read the files themselves
        from softobs.io.results import check_table_format

        # a typo in a path, or a missing pyarrow, is told before the second of the model
        # and tables; the marker map is every log's, but several logs are each their own
        # failure (and --pressure goes with one log)
        check_inputs(logs[0] if len(logs) == 1 else None, marker_map=marker_map,
                     pressure_path=pressure_path)
        check_table_format(table_format)
    # a report/ goes with the old results it was made from, once the new ones are in
    reports = {out for out in outs if force and os.path.isdir(os.path.join(out, "report"))}

    from softobs.app.batch import Shared, run_many
    from softobs.app.pipeline import ReadOptions
    from softobs.observe.observer import check_settings

    ctx = click.get_current_context()
    rcfg, ocfg, model, tables, note = resolve_tables(ctx, robot, observer, tables_path, quiet)
    over = {k: v for k, v in (("model", model_name), ("measurement", measurement)) if v}
    if over:
        ocfg = dataclasses.replace(ocfg, **over)
    try:
        check_settings(ocfg)
    except ConfigError as exc:
        if not over:
            raise
        given = " ".join(f"--{k} {v}" for k, v in over.items())
        raise ConfigError(f"{exc} (with {given} from the command line)") from None
    if contacts:
        ocfg = dataclasses.replace(ocfg, contact_estimator=contacts)
        over["contacts"] = contacts
    read = ReadOptions(fmt=fmt, marker_map=marker_map, pressure_path=pressure_path,
                       pressure_unit=pressure_unit, marker_unit=marker_unit,
                       hold_pressure=hold_pressure)
    shared = Shared(rcfg=rcfg, ocfg=ocfg, model=model, tables=tables, read=read,
                    method=method, tables_path=tables_path, force=force,
                    command=shlex.join(["softobs", *sys.argv[1:]]),
                    configs={"robot_yaml": rcfg.text, "observer_yaml": ocfg.text,
                             "overrides": over}, tables_note=note,
                    per_sample_forces=per_sample_forces, markers_frame=markers_frame,
                    force_residual=force_residual, table_format=table_format)
    stages = {"read": 1, "estimated": 2, "written": 3}
    n_done = [0]
    with _Progress("estimate", 3 * len(logs), quiet) as bar:
        def progress(i, msg):             # one log in this process: its stages
            if msg in stages:
                bar.update(3 * n_done[0] + stages[msg])
            else:                         # warnings are shown even with --quiet
                bar.say(msg, quiet and not msg.startswith("Warning"))

        def done(i, res):
            n_done[0] += 1
            bar.update(3 * n_done[0])
            if jobs != 1 or dask_address:   # in-process runs said their warnings already
                for msg in res.messages:     # warnings are shown even with --quiet
                    bar.say(msg, quiet and not msg.startswith("Warning"))
            if res.ok:                       # failures are listed at the end
                bar.say("\n".join(res.lines), quiet)
                if res.out in reports:
                    bar.say(f"Warning: {res.out}/report (made from the old results) was "
                            f"removed with them; rerun 'softobs report {res.out}'", False)

        results = run_many(shared, logs, outs, jobs=jobs, dask=dask_address, done=done,
                           progress=progress)
    failed = [r for r in results if not r.ok]
    if failed:
        for r in failed:          # the log's name once: most errors begin with it
            named = r.error.startswith(f"{r.path}:")
            _say(f"failed: {r.error}" if named else f"failed: {r.path}: {r.error}")
        raise click.ClickException(f"{len(failed)} of {len(logs)} logs failed: "
                                   f"{', '.join(r.path for r in failed)}")


LOG_SUFFIXES = (".csv.gz", ".csv", ".c3d", ".gz")


def log_stem(path: str) -> str:
    """Return the log's name without a known suffix ('run.v1.csv.gz' -> 'run.v1')."""
    name = Path(path).name
    for suffix in LOG_SUFFIXES:
        if name.lower().endswith(suffix):
            name = name[: -len(suffix)]
            break
    from softobs.atomic import safe_name

    return safe_name(name.lstrip("."), "log")


def result_folders(logs, output) -> list[str]:
    """One results folder per log; clashing names take their parent folder's name."""
    from softobs.atomic import safe_name

    if output is not None and len(logs) == 1:
        return [output]
    base = output if output is not None else os.path.join("build", "estimate")
    plain = [log_stem(p) for p in logs]
    clash = {s for s in plain if plain.count(s) > 1}
    stems = [f"{safe_name(Path(p).resolve().parent.name, 'root')}_{s}" if s in clash else s
             for p, s in zip(logs, plain, strict=True)]
    if len(set(stems)) != len(stems):
        dup = sorted({s for s in stems if stems.count(s) > 1})
        raise click.UsageError(f"several logs would write to the same results folder "
                               f"({', '.join(dup)}); give them distinct names")
    return [os.path.join(base, s) for s in stems]


# --------------------------------------------------------------------------- benchmark
@main.command(epilog="""\b
Example:
  softobs benchmark --quick --scenarios contact,ramp_free -o build/benchmark""")
@click.option("--scenarios", default=None,
              help="Comma-separated: contact, ramp_free, experiment, case1-3, noise, dropout "
                   "(default: all).")
@click.option("--methods", default=None, help="Comma-separated methods (default: all).")
@click.option("-o", "--output", default="build/benchmark", show_default=True,
              help="Folder for RESULTS.md, methods.csv and the plots.")
@click.option("--quick", is_flag=True, help="Short scenarios, no tuning grid (CI).")
@click.option("--force", is_flag=True, help="Replace an existing output folder.")
@click.option("--quiet", is_flag=True, help="No progress messages.")
def benchmark(scenarios, methods, output, quick, force, quiet):
    """Every estimator on the same model and data: accuracy, false torque, speed."""
    from softobs.app.benchmark import run_benchmark
    from softobs.atomic import ResultsFolder

    def split(text):
        return [x.strip() for x in text.split(",") if x.strip()] if text else None

    import json

    _check_folders([output], force)          # --force replaces only what softobs wrote
    with ResultsFolder(output, force=force) as rf, \
            _Progress("benchmark", 1.0, quiet) as bar:   # replaced atomically at the end
        run_benchmark(split(scenarios), rf.staging, methods=split(methods), quick=quick,
                      progress=None if quiet else (    # the staged path is not news
                          lambda msg: None if msg.startswith("wrote ") else bar.say(msg)),
                      step=bar.update)
        files = sorted(os.path.relpath(os.path.join(d, f), rf.staging).replace(os.sep, "/")
                       for d, _, fs in os.walk(rf.staging) for f in fs)
        rf.write_text("manifest.json", json.dumps(     # so that --force may replace it
            {"softobs_version": __version__, "command": "softobs benchmark",
             "files": [*files, "manifest.json"]}, indent=2, sort_keys=True) + "\n")
    click.echo(os.path.join(output, "RESULTS.md"))


@main.command(epilog="""\b
Example:
  softobs tune data/ramp_free.csv.gz --tables build/tables.npz -o build/observer-tuned.yaml""")
@click.argument("log", type=click.Path(dir_okay=False))
@click.option("--tables", "tables_path", default=None, help="Operating-point tables (.npz).")
@click.option("--robot", default=DEFAULT_ROBOT, show_default=True, help="Robot config.")
@click.option("--observer", default=DEFAULT_OBSERVER, show_default=True,
              help="Observer config to start from.")
@click.option("--pressure-unit", type=click.Choice(["psi", "kPa", "Pa"]), default="psi",
              show_default=True)
@click.option("-o", "--output", default=None,
              help="Write the observer config with the chosen L and torque filter here.")
@click.option("--force", is_flag=True, help="Replace an existing -o file.")
@click.option("--quiet", is_flag=True, help="No progress bar or messages.")
def tune(log, tables_path, robot, observer, pressure_unit, output, force, quiet):
    """Pick L and the torque filter for a log from its noise floor (docs/benchmark.md)."""
    import json
    import re

    from softobs.app.pipeline import ReadOptions, read_root, without_base
    from softobs.atomic import atomic_write_text
    from softobs.config.parse import parse_observer_config
    from softobs.observe.tune import tune as tune_log

    if output:
        refuse_existing(output, force, "config file")
    ctx = click.get_current_context()
    rcfg, ocfg, model, tables, _ = resolve_tables(ctx, robot, observer, tables_path, quiet)
    lg, _ = read_root(log, rcfg, model, tables, ReadOptions(pressure_unit=pressure_unit))
    lg = without_base(lg, model.marker_disc)
    new, report_ = tune_log(model, tables, ocfg, lg)
    L, tf = new.gains[0].L, new.torque_filter
    click.echo(json.dumps(report_, indent=2, sort_keys=True, default=float))
    click.echo(f"chosen: L = {L:.4g} rad/s^3, torque_filter = {tf:.4g} s")
    if output:
        text = re.sub(r"(?m)^(\s+L:\s*)[-+0-9.eE]+", lambda m: f"{m.group(1)}{L:.6g}", ocfg.text)
        text = re.sub(r"(?m)^(\s+torque_filter:\s*)[-+0-9.eE]+",
                      lambda m: f"{m.group(1)}{tf:.6g}", text)
        check = parse_observer_config(text, output)
        if check.gains[0].L != float(f"{L:.6g}") or check.torque_filter != float(f"{tf:.6g}"):
            raise DataError(f"{ocfg.source}: could not place L and torque_filter in the "
                            f"config text; set them by hand (L = {L:.4g}, torque_filter = "
                            f"{tf:.4g})")
        atomic_write_text(output, text)
        _say(f"wrote {output}", quiet)


# --------------------------------------------------------------------------- report
@main.command(epilog="""\b
Example:
  softobs report build/estimate/contact
  (then open build/estimate/contact/report/index.html in a browser)""")
@click.argument("results_dir", type=click.Path(file_okay=False))
@click.option("-o", "--output", default=None, help="Report folder; default DIR/report.")
@click.option("--robot", default=None, help="Robot config for the 3-D poses "
              "(default: the one recorded in the results' manifest).")
@click.option("--all-coords", is_flag=True, help="Plot every coordinate, not a selection.")
@click.option("--force", is_flag=True, help="Replace an existing report folder.")
@click.option("--quiet", is_flag=True, help="No progress bar.")
def report(results_dir, output, robot, all_coords, force, quiet):
    """Figures, tables and an HTML page for a results folder, findings first."""
    from softobs.report.page import build_report

    out = output or os.path.join(results_dir, "report")
    refuse_existing(out, force, "report folder", folder=True)
    with _Progress("report", 1.0, quiet) as bar:
        index = build_report(results_dir, out, robot=robot, all_coords=all_coords,
                             force=force, progress=bar.update)
    click.echo(index)


# --------------------------------------------------------------------------- calibrate
@main.command(epilog="""\b
Example:
  softobs calibrate data/calibration/CAL.yaml -o build/calibrated.yaml --report build/cal
  softobs precompute --robot build/calibrated.yaml""")
@click.argument("cal_file", metavar="CAL.yaml", type=click.Path(dir_okay=False))
@click.option("--robot", default=DEFAULT_ROBOT, show_default=True,
              help="Nominal robot config (the prior's centre).")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False),
              help="Calibrated robot config to write (calibration.json goes beside it).")
@click.option("--report", "report_dir", default=None, type=click.Path(file_okay=False),
              help="Also write an HTML page and figures here.")
@click.option("--force", is_flag=True, help="Replace an existing -o file and --report folder.")
@click.option("--quiet", is_flag=True, help="No progress messages.")
def calibrate(cal_file, robot, output, report_dir, force, quiet):
    """Fit the robot's parameters to logs of the robot; write a robot config."""
    from softobs.calibrate.config import load_calibration
    from softobs.calibrate.run import calibrate as run_calibration
    from softobs.calibrate.run import write_calibration
    from softobs.config.parse import load_robot_config

    if os.path.isdir(output):
        raise DataError(f"{output}: is a folder; -o names the robot config to write")
    refuse_existing(output, force, "robot config")         # before any work
    if report_dir:
        refuse_existing(report_dir, force, "report folder", folder=True)
    cal = load_calibration(cal_file)
    rcfg = load_robot_config(resolve(robot))
    calib = run_calibration(cal, rcfg, say=lambda m: _say(m, quiet))
    if report_dir:
        from softobs.report.calibration import build_calibration_report

        pages = build_calibration_report(calib, report_dir, say=lambda m: _say(m, quiet))
    for w in calib.warnings:
        _say(f"Warning: {w}")
    written = write_calibration(calib, output)
    if report_dir:
        written += pages
    click.echo(calib_summary(calib))
    _say("wrote " + ", ".join(written), quiet)


def calib_summary(calib) -> str:
    """Summarise a calibration in a few lines: residuals, parameters moved, identifiability."""
    rep = calib.report
    lines = [f"{'log':<28} {'holds':>5} {'marker rms before':>18} {'after':>8}"]
    for lg in rep["logs"]:
        lines.append(f"{os.path.basename(lg['log']):<28} {lg['holds']:>5} "
                     f"{lg['marker_rms_before_m'] * 1e3:>15.3f} mm "
                     f"{lg['marker_rms_after_m'] * 1e3:>5.3f} mm")
    moved = sorted(rep["parameters"], key=lambda p: -abs(p["estimate"] - p["nominal"])
                   / max(p["prior_sd"] * (abs(p["nominal"]) if p["relative"] else 1.0), 1e-300))
    lines.append("largest changes (nominal -> estimate +- sd):")
    for p in moved[:8]:
        lines.append(f"  {p['name']:<18} {p['nominal']:.5g} -> {p['estimate']:.5g} "
                     f"+- {p['sd']:.2g}")
    idn = rep["identifiability"]
    few = ", ".join(idn["at_prior"][:6]) + (", ..." if len(idn["at_prior"]) > 6 else "")
    lines.append(f"{idn['n_determined']} parameter combinations determined; "
                 f"{len(idn['at_prior'])} parameters stay near their prior"
                 + (f" ({few})" if idn["at_prior"] else ""))
    sug = idn.get("suggestion")
    if sug:
        names = sorted(sug["before"], key=lambda k: sug["after"][k] / sug["before"][k])[:3]
        lines.append(f"a known load of {sug['force']:g} N on disc {sug['disc']} along "
                     f"{sug['direction']} (world) at {sug['pressure_psi']:g} psi would "
                     "pin down " + ", ".join(
                         f"{k} ({sug['before'][k]:.0%} -> {sug['after'][k]:.0%} of the prior sd)"
                         for k in names))
    return "\n".join(lines)


def run(argv=None) -> None:
    """Run the ``softobs`` command line and end the process: the console script.

    Once the command is done, its output flushed and the exit handlers run (``atexit``:
    multiprocessing's, logging's), the process ends with :func:`os._exit`, skipping the
    interpreter's teardown: destroying every module (numba's compiled code, scipy,
    pandas), mostly full garbage collections, of which nothing matters once the results
    are on disk.
    While another thread still runs, or when a stream cannot be flushed (a closed pipe),
    the ordinary exit is taken instead. ``main`` itself (tests, ``CliRunner``) is
    unchanged.

    Parameters
    ----------
    argv : list of str, optional
        The arguments (default: ``sys.argv[1:]``).
    """
    import atexit
    import threading

    try:
        main.main(args=argv)          # standalone mode: always ends in SystemExit
        status = 0
    except SystemExit as exc:
        status = exc.code
    if status is None:
        status = 0
    elif not isinstance(status, int):
        click.echo(str(status), err=True)
        status = 1
    finish = getattr(atexit, "_run_exitfuncs", None)
    if finish is None or threading.active_count() > 1:
        sys.exit(status)
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        finish()
        sys.stdout.flush()            # what the exit handlers printed
        sys.stderr.flush()
    except (OSError, ValueError):
        sys.exit(status)
    os._exit(status)


if __name__ == "__main__":  # pragma: no cover
    run()
