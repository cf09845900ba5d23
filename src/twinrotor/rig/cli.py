"""``twinrotor twin`` and ``twinrotor run``."""

from __future__ import annotations

import argparse
import ipaddress
import os
import sys
from pathlib import Path

LOOPBACK = "127.0.0.1"


def _is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def _rt_priority(text: str) -> int:
    """``--rt-priority``: a SCHED_FIFO priority, an integer in 1..99 (Linux's range)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected an integer in 1..99, got {text[:20]!r}") from None
    if not 1 <= value <= 99:
        shown = text if len(text) <= 20 else f"{text[:8]}...({len(text)} digits)"
        raise argparse.ArgumentTypeError(f"expected an integer in 1..99, got {shown}")
    return value


def _priority(value: int | None, who: str) -> None:
    """SCHED_FIFO at ``value`` if asked for (Linux, needs the privilege); else a warning."""
    if value is None:
        return
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(value))
    except (AttributeError, OSError) as exc:
        print(f"twinrotor {who}: warning: no real-time priority ({exc})", file=sys.stderr)


def add_twin_parser(sub) -> None:
    p = sub.add_parser("twin", help="a virtual rig speaking the UDP protocol",
                       description="Serve the compiled plant (sensors, delay, disturbances of "
                       "the config; the encoders and noise [rig] declares) over UDP; 0 V "
                       "after [rig] watchdog_after s without a command. Prints a JSON "
                       "summary when stopped (Ctrl-C / SIGTERM).")
    p.add_argument("--port", type=int, required=True, help="UDP port (0: any free one)")
    p.add_argument("--host", help=f"address to bind (default {LOOPBACK}; anything else is "
                   "reachable from the network and prints a warning)")
    p.add_argument("--config", type=Path, action="append", help="TOML configuration "
                   "(plant, sensors, dt); repeat it to lay files over each other in order")
    p.add_argument("--lockstep", action="store_true",
                   help="advance one period per command instead of in wall-clock time")
    p.add_argument("--record", type=Path, metavar="FILE",
                   help="write what the twin applied (CSV), as it goes")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an existing --record FILE that a twin wrote")
    p.add_argument("--rt-priority", type=_rt_priority, metavar="P",
                   help="run under SCHED_FIFO priority P (1-99; Linux, privileged)")
    p.set_defaults(handler=_twin)


def _twin(args: argparse.Namespace) -> int:
    from twinrotor.cli._common import terminate_as_interrupt
    from twinrotor.config import ConfigError
    from twinrotor.folders import input_files
    from twinrotor.rig.sensors import simulated_rig_config
    from twinrotor.rig.settings import load_rig_settings
    from twinrotor.rig.twin import open_record, serve
    from twinrotor.simulation.run import resolve_config

    cfg = resolve_config(args.config)
    safety = load_rig_settings(args.config, cfg.params, cfg.dt)
    if safety.tacho_scale != 1.0:
        raise ConfigError(f"[rig] tacho_scale = {safety.tacho_scale!r}: the twin sends the "
                          "rotor speeds in rad/s; give it a config with tacho_scale = 1")
    cfg = simulated_rig_config(cfg, safety)  # the sensors [rig] declares, simulated
    host = args.host or LOOPBACK
    if not _is_loopback(host):
        print(f"twinrotor twin: warning: binding {host}: the twin is reachable from the "
              "network and applies any well-formed command it receives", file=sys.stderr)
    if not 0 <= args.port < 65536:
        raise ValueError(f"--port {args.port} is not a UDP port")
    record = None
    if args.record is not None:  # checked and created now, not when the twin stops
        record = open_record(args.record, overwrite=args.overwrite,
                             inputs=input_files(args.config, cfg))
    with terminate_as_interrupt():
        _priority(args.rt_priority, "twin")
        return serve(cfg, host, args.port, lockstep=args.lockstep,
                     watchdog_after=safety.watchdog_after, record=record)


def add_run_parser(sub) -> None:
    p = sub.add_parser("run", help="run a controller against a rig in real time",
                       description="Fixed-rate control loop against a rig (udp://HOST:PORT "
                       "or 'sim' for the in-process plant); writes trajectory.csv (with "
                       "timing columns, as the run goes), timing.json and config.toml.")
    p.add_argument("--rig", required=True, help="udp://HOST:PORT, or sim: the config's plant "
                   "in this process, in lock-step (as fast as it computes, not real time)")
    p.add_argument("--config", type=Path, action="append",
                   help="TOML configuration ([estimator], [rig], ...); repeat it to lay files "
                   "over each other in order (a later file's keys win)")
    p.add_argument("--experiment", type=Path, metavar="DIR",
                   help="play the identification experiment 'twinrotor experiment NAME --out "
                   "DIR' wrote (DIR/run.toml, with any --config laid over it, such as your "
                   "rig.toml): says which axis to pin and where the beam starts, and "
                   "checks both")
    p.add_argument("--duration", type=float,
                   help="run time in s (required, except with --experiment: its duration)")
    p.add_argument("--out", type=Path, required=True, help="output folder")
    p.add_argument("--lockstep", action="store_true",
                   help="one period per rig answer instead of in wall-clock time")
    p.add_argument("--allow-remote", action="store_true",
                   help="allow a rig that is not on the loopback interface")
    p.add_argument("--overwrite", action="store_true",
                   help="replace an --out folder of an earlier run (once this run's first "
                        "period is on disk)")
    p.add_argument("--rt-priority", type=_rt_priority, metavar="P",
                   help="run under SCHED_FIFO priority P (1-99; Linux, privileged)")
    p.set_defaults(handler=_run)


def _run_config(args: argparse.Namespace) -> list[Path]:
    """The config files of a run: the run.toml of --experiment DIR (if given), then each
    --config in order."""
    configs = list(args.config or ())
    if args.experiment is None:
        if args.duration is None:
            raise ValueError("give --duration (or --experiment DIR, which has its own)")
        return configs
    path = args.experiment / "run.toml"
    if not path.is_file():
        raise ValueError(f"--experiment {str(args.experiment)!r} holds no run.toml; write "
                         f"one with 'twinrotor experiment NAME --out {args.experiment}'")
    return [path, *configs]


def _experiment_name(path: Path) -> str | None:
    """NAME of the '# twinrotor experiment NAME: ...' line ``write_experiment`` puts first."""
    first = path.read_text().partition("\n")[0]
    prefix = "# twinrotor experiment "
    return first[len(prefix):].partition(":")[0] if first.startswith(prefix) else None


def _announce_experiment(path: Path, cfg, safety) -> None:
    """Print what the experiment needs on the rig; wait for Enter on a terminal."""
    from twinrotor.identify.experiments import EXPERIMENTS
    from twinrotor.rig.checks import pin_instructions

    name = _experiment_name(path)
    what = f": {EXPERIMENTS[name].excites}" if name in EXPERIMENTS else ""
    print(f"twinrotor run: experiment {name or path.parent.name!r}{what}")
    for line in pin_instructions(cfg, safety):
        print(f"  {line}")
    if sys.stdin.isatty():
        input("twinrotor run: press Enter when the rig is ready (Ctrl-C: abort) ")
    sys.stdout.flush()


def predictive_note(cfg, *, lockstep: bool) -> str | None:
    """What a real-time run of cascade-robust's predictive stage without a plan_latency
    should know (None: nothing)."""
    ctrl = cfg.controller
    if lockstep or getattr(ctrl, "horizon", 0.0) == 0.0 or ctrl.plan_latency > 0.0:
        return None
    return ("cascade-robust's predictive stage re-plans beside the loop (about 6 ms a "
            "plan, more beside a busy loop) and uses each plan once it arrives; set "
            "[controller.predictive] plan_latency to about the plan_time_max_s of "
            "timing.json so that a simulation of the config predicts the rig")


def planning_note(cfg, *, simulated: bool) -> str | None:
    """What a run of cascade-robust's predictive stage against a rig should know: the stage
    plans on the config's model, tuned on exact rates (None: nothing to say)."""
    if simulated or getattr(cfg.controller, "horizon", 0.0) == 0.0:
        return None
    return (f"cascade-robust's predictive stage plans {cfg.controller.horizon:g} s ahead on "
            "the config's model and is tuned on exact rates; on models identified on rigs "
            "of another form its plans made the tracking worse. configs/cascade-robust-rig.toml "
            "runs the law without it ([controller.predictive] horizon = 0), see "
            "docs/on-your-rig.md")


def _timing_line(report: dict, cfg) -> str:
    """The final line's account of the run's timing (in lock-step: none, the rig paces it)."""
    head = f"{report['periods']} periods at {1 / cfg.dt:g} Hz"
    if report.get("mode") == "lock-step":
        return (f"{head} in lock-step (estimator {cfg.options.estimator!r}), "
                f"packets {report['packets']}")
    return (f"{head} in real time (estimator {cfg.options.estimator!r}), jitter p99 "
            f"{1e3 * report['jitter_p99_s']:.3f} ms, overruns {report['overruns']}, "
            f"bridged {report['bridged_periods']} (longest gap "
            f"{1e3 * report['longest_gap_s']:.0f} ms), packets {report['packets']}")


def _run(args: argparse.Namespace) -> int:
    from twinrotor.cli._common import terminate_as_interrupt
    from twinrotor.folders import check_out_folder, input_files
    from twinrotor.limits import check_run
    from twinrotor.rig import SimRig, UdpRig
    from twinrotor.rig.checks import measurement_checks
    from twinrotor.rig.protocol import measurement_limits
    from twinrotor.rig.runner import measured_only, run
    from twinrotor.rig.sensors import rig_sensors, simulated_rig_config, uses_rates
    from twinrotor.rig.settings import load_rig_settings
    from twinrotor.rig.udp import parse_rig_url
    from twinrotor.simulation.run import resolve_config

    config = _run_config(args)
    cfg = measured_only(resolve_config(config, duration=args.duration))
    check_run(cfg.n_steps, cfg.dt, args.out)  # the log's size, before the rig is opened
    for note in (predictive_note(cfg, lockstep=args.lockstep or args.rig == "sim"),
                 planning_note(cfg, simulated=args.rig == "sim")):
        if note:
            print(f"twinrotor run: note: {note}", file=sys.stderr)
    safety = load_rig_settings(config, cfg.params, cfg.dt)
    inputs = input_files(config, cfg)
    # before the rig is opened; the run checks again, holding the folder's lock, and an
    # earlier run's files go only once this run's first period is on disk
    check_out_folder(args.out, overwrite=args.overwrite, inputs=inputs)
    if args.rig == "sim":
        rig = SimRig(simulated_rig_config(cfg, safety), safety.tacho_scale)
    else:
        host, port = parse_rig_url(args.rig)
        if not _is_loopback(host) and not args.allow_remote:
            raise ValueError(f"--rig {args.rig!r} is not on the loopback interface; "
                             "pass --allow-remote to control a rig over the network")
        rig = UdpRig(host, port, lockstep=args.lockstep, timeout=safety.timeout,
                     limits=measurement_limits(cfg.params))
    sensors = rig_sensors(cfg, safety, simulated=args.rig == "sim")
    checks = measurement_checks(cfg, safety, lockstep=rig.lockstep,
                                experiment=args.experiment is not None)
    if args.experiment is not None:
        _announce_experiment(config[0], cfg, safety)
    with terminate_as_interrupt():
        _priority(args.rt_priority, "run")
        report = run(rig, cfg, safety, args.out,
                     on_start=lambda: print("twinrotor run: started", flush=True),
                     sensors=sensors, checks=checks, overwrite=args.overwrite, inputs=inputs)
    print(f"twinrotor run: {_timing_line(report, cfg)}; files in {args.out}/")
    if cfg.options.estimator == "kalman" and uses_rates(cfg):
        print(f"twinrotor run: angle sensors: {sensors.describe()}")
    return 0
