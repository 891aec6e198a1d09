"""``executive run``: do an action with whatever is on the table, in the simulator or on the robot.

Builds the devices from the robot configuration (``--backend sim`` by default: the
simulated world of ``drivers.sim_world`` with a demo scene ``<action>-demo``, or
``--objects N --seed S`` random objects; ``--backend hardware`` connects to the zenoh
device nodes with ``--connect EP`` (default tcp/127.0.0.1:7447) and ``--robot NAME``, and
takes ``--scene``/``--objects`` as the scene an ``executive serve-sim`` serves, for its
camera's segmentation parameters and the catalogue), the macgyver tree with the real ranker
(``scorers.ranking`` with the shipped models), and ticks it to the end with live
progress on stderr. Prints a summary, or with ``--json`` one JSON object: action,
success, solution, attempts, ranking_size, seconds (then the run's end_reason,
candidates, warnings, fault, aborted and tick statistics).

Exit codes: 0 success, 1 nothing worked, 2 usage or configuration error, 3 device
fault, 130 aborted (Ctrl-C, ``executive control abort``, ``--timeout``), 143 terminated
(SIGTERM, what systemd and docker send). While the tree ticks, SIGTERM is handled as
Ctrl-C is: the arm is stopped first, the running jobs are cancelled, the recording ends
with ``run_ended`` and the summary is printed. Before (connecting, loading the models)
and after (writing the report), SIGTERM unwinds the command as Ctrl-C would, closing the
devices, and exits 143 too.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading
from collections import Counter
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

from drivers.registry import SharedResources, create_devices
from executive import blackboard as bb
from executive.config import BACKENDS, RobotConfig, load_robot_config
from executive.monitoring.publisher import MONITOR_ENDPOINT
from executive.output import Output
from executive.trees.run_loop import RunEvent, RunReport
from executive.zenoh_flags import add_zenoh_flags
from scorers.errors import ConfigError
from scorers.segmentation import SegmentationParams

NAME = "run"
HELP = "do an action with the objects on the table (simulator or robot)"
EXAMPLES = [
    "executive run --action squeegee --backend sim",
    "executive run --action hit --objects 10 --seed 3 --max-attempts 3",
    "executive run --action flip --strategy rule --json",
    "executive run --action scoop --gui --record runs/scoop.jsonl",
    "executive run --action rake --backend hardware --config robot.toml",
    "executive run --action squeegee --backend hardware --connect tcp/127.0.0.1:7447 "
    "--scene squeegee-demo",
]
RUN_ACTIONS = ("hit", "scoop", "flip", "screw", "rake", "squeegee")
STRATEGIES = ("direct", "rule", "substitution")

# The simulated camera renders z-buffer depth with no sensor noise model, and the table
# top is flat, so its points fit the plane far closer than a real camera's: the sim path
# keeps points 1 mm above the table (cards, coins and plates are 0.8-3 mm thick; with the
# default 1 cm they vanish), and crops to the table (the Panda's base stands beside it,
# its hand hangs 0.49 m above it). tests/sim/test_sim_drivers.py checks that every object
# of a demo scene is found, and nothing else.
SIM_MIN_HEIGHT = 0.001
SIM_PLANE_DISTANCE = 0.0015
SIM_MAX_HEIGHT = 0.3


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags of ``executive run``."""
    parser.add_argument("--action", required=True, choices=RUN_ACTIONS, help="the action to do")
    parser.add_argument(
        "--backend", default="sim", choices=tuple(BACKENDS), help="simulator or robot (default sim)"
    )
    scene = parser.add_mutually_exclusive_group()
    scene.add_argument(
        "--scene",
        help="a demo scene of the simulator (default: <action>-demo); with --backend hardware, "
        "the scene `executive serve-sim` serves (for its camera's segmentation and catalogue)",
    )
    scene.add_argument(
        "--objects", type=int, help="a random scene of N objects (with --seed; as --scene)"
    )
    parser.add_argument("--seed", type=int, help="the random scene's seed (default 0)")
    parser.add_argument(
        "--strategy", default="direct", choices=STRATEGIES, help="arbitration (default direct)"
    )
    parser.add_argument(
        "--max-attempts", type=int, default=None, help="attempts before giving up (default: all)"
    )
    parser.add_argument(
        "--in-rank-order",
        action="store_true",
        help="try the ranking strictly in order (default: after a failure, candidates that "
        "need the object it blamed go last)",
    )
    parser.add_argument(
        "--shape-model",
        metavar="toolweb|sim|PATH",
        help="shape scorers: toolweb (trained on real scans), sim (learned from the "
        "simulator's trials) or the path of a sim_shape.pt trained by `executive train "
        "sim-shape --out DIR`; default: the configuration's [scoring] shape, which is sim "
        "when the camera is simulated",
    )
    parser.add_argument("--gui", action="store_true", help="open the simulator's window")
    parser.add_argument(
        "--capabilities",
        type=Path,
        metavar="FILE.json",
        help="capabilities per segment name (pierces, grasps, magnets, grasp_opening, and a "
        "known 'material' used instead of the predicted one); an entry replaces the scene's",
    )
    parser.add_argument(
        "--config", type=Path, help="robot configuration TOML (see executive/config.py)"
    )
    parser.add_argument(
        "--record",
        type=Path,
        help="record every snapshot and event to this JSONL file (default runs/<UTC time>.jsonl)",
    )
    parser.add_argument("--no-record", action="store_true", help="do not record the run")
    parser.add_argument(
        "--no-publish",
        action="store_true",
        help="no snapshots or operator controls over zenoh (the run is still recorded)",
    )
    parser.add_argument(
        "--monitor-listen",
        default=None,
        metavar="EP",
        help=f"where monitors and controls connect (default: --monitor-zenoh-config's "
        f"listeners, else {MONITOR_ENDPOINT}); another address than loopback lets anyone who "
        "reaches it watch and steer the run, unless the configuration sets TLS and access control",
    )
    parser.add_argument(
        "--monitor-zenoh-config",
        metavar="FILE",
        help="zenoh JSON5 configuration of the monitoring session (TLS with client "
        "certificates, access control on who may pause and abort: docs/security.md)",
    )
    parser.add_argument(
        "--timeout", type=float, default=None, help="abort the run after this many seconds"
    )
    add_zenoh_flags(parser, title="zenoh devices (--backend hardware)")


#: Key of the run's monitoring session in the shared resources (closed with the devices).
MONITORING_SESSION = "zenoh.monitoring"


def install_monitoring_session(args: argparse.Namespace, shared: SharedResources) -> Any:
    """Open the monitoring session (snapshots, controls) from ``--monitor-listen`` and
    ``--monitor-zenoh-config``, unless ``--no-publish``; None then. Opened before the world
    and the recording: a port in use is a usage error that leaves nothing behind."""
    if args.no_publish:
        if args.monitor_listen or args.monitor_zenoh_config:
            raise ConfigError("--monitor-listen and --monitor-zenoh-config need publishing")
        return None
    from drivers.zenoh_common.options import ZenohOptions
    from drivers.zenoh_common.session import SharedSession, open_session

    options = ZenohOptions(
        listen=(args.monitor_listen,) if args.monitor_listen else (),
        config_file=str(args.monitor_zenoh_config) if args.monitor_zenoh_config else None,
        robot=args.robot,
        listen_flag="--monitor-listen",
        fallback_listen=(MONITOR_ENDPOINT,),
    )
    holder = SharedSession(open_session(options), options)
    shared.put(MONITORING_SESSION, holder)
    return holder.session


def install_device_session(
    args: argparse.Namespace, config: RobotConfig, shared: SharedResources
) -> None:
    """Open the zenoh devices' session from the flags (unless the config file sets it)."""
    from drivers.zenoh_common.options import CONNECTION_SETTINGS, DEFAULT_ENDPOINT
    from drivers.zenoh_common.session import install_session
    from executive.zenoh_flags import endpoints_given, options_from_args

    zenoh_sections = [s for s in config.devices.values() if s.get("backend") == "zenoh"]
    flags_given = endpoints_given(args)
    if not zenoh_sections:
        if flags_given:
            raise ConfigError("--connect, --listen and --zenoh-config are for zenoh devices")
        return
    configured = any(key in s for s in zenoh_sections for key in CONNECTION_SETTINGS)
    if configured and not flags_given:
        return
    install_session(shared, options_from_args(args, default_connect=(DEFAULT_ENDPOINT,)))


def sim_world_settings(args: argparse.Namespace, config: RobotConfig) -> dict[str, Any]:
    """The world settings from the flags, then the config's [sim], then the defaults."""
    sim = dict(config.sim)
    if (
        args.seed is not None
        and args.scene is None
        and args.objects is None
        and "objects" not in sim
    ):
        raise ConfigError("--seed lays out a random scene: give --objects N with it")
    if args.scene is not None or args.objects is not None:
        sim.pop("scene", None)
        sim.pop("objects", None)
    if args.scene is not None:
        sim["scene"] = args.scene
    if args.objects is not None:
        if args.objects < 1:
            raise ConfigError(f"--objects must be at least 1, got {args.objects}")
        sim["objects"] = args.objects
    if args.seed is not None:
        sim["seed"] = args.seed
    if args.gui:
        sim["gui"] = True
    if "objects" in sim:
        sim["action"] = args.action
        sim.setdefault("seed", 0)
    else:
        sim.setdefault("scene", f"{args.action}-demo")
        if "seed" in sim:
            raise ConfigError("a demo scene has its own layout seed: use --objects N --seed S")
        sim.pop("action", None)
    return sim


def sim_segmentation_params(table_extent: tuple[float, float, float, float], table_height: float):
    """Segmentation parameters for the simulated camera (see the constants above)."""
    x_min, x_max, y_min, y_max = table_extent
    return SegmentationParams(
        min_height=SIM_MIN_HEIGHT,
        plane_distance=SIM_PLANE_DISTANCE,
        max_height=SIM_MAX_HEIGHT,
        workspace=((x_min, y_min, table_height - 0.05), (x_max, y_max, table_height + 0.5)),
    )


def make_segmenter(
    params: SegmentationParams | None, capabilities: Mapping[str, Any]
) -> Callable[[Any], list[bb.Observation]]:
    """A Segmenter: tabletop segmentation, clusters named by the camera's labels if it has
    them (and merged when one object fell into several), capabilities by name."""
    from scorers.segmentation import segment_frame

    def segment(frame: Any) -> list[bb.Observation]:
        found = segment_frame(frame.rgbd, params)
        clusters: dict[str, list[np.ndarray]] = {}
        for index, item in enumerate(found.objects, start=1):
            name = f"object_{index}"
            if frame.labels is not None:
                labels = np.asarray(frame.labels).ravel()[item.indices]
                counts = Counter(int(label) for label in labels if int(label) in frame.label_names)
                if counts:
                    name = frame.label_names[counts.most_common(1)[0][0]]
            clusters.setdefault(name, []).append(np.asarray(item.points))
        return [
            bb.Observation(
                name=name, points=np.vstack(parts), capabilities=capabilities.get(name, {})
            )
            for name, parts in clusters.items()
        ]

    return segment


def served_sim_knowledge(
    args: argparse.Namespace, config: RobotConfig
) -> tuple[SegmentationParams, dict[str, Any]]:
    """For a robot that is ``executive serve-sim``: its camera's segmentation parameters
    and the catalogue's capabilities, from a local copy of the served scene (built, read,
    closed; the devices stay remote). Demo and seeded scenes are laid out the same each time.
    """
    from drivers.sim_world import SimSession, SimWorldSettings, catalogue_capabilities

    settings = SimWorldSettings.from_mapping(
        sim_world_settings(args, config), where="--scene/--objects"
    )
    session = SimSession(settings)
    try:
        world = session.world
        params = sim_segmentation_params(world.table_extent, world.table_height)
        return params, catalogue_capabilities(session)
    finally:
        session.close()


def _check_args(args: argparse.Namespace) -> None:
    if args.max_attempts is not None and args.max_attempts < 1:
        raise ConfigError(f"--max-attempts must be at least 1, got {args.max_attempts}")
    if args.timeout is not None and not args.timeout > 0:
        raise ConfigError(f"--timeout must be positive, got {args.timeout}")


def execute(
    args: argparse.Namespace,
    out: Output,
    *,
    on_event: Callable[[RunEvent], None] | None = None,
    handle_sigint: bool = True,
) -> RunReport:
    """Build everything from ``args``, run the tree, close the devices; the report."""
    from drivers.sim_world import SHARED_KEY, SimSession, SimWorldSettings, catalogue_capabilities
    from executive.behaviours.score import ScorersRanker
    from executive.monitoring import attach_monitoring
    from executive.monitoring.recorder import default_recording_path
    from executive.trees.macgyver import Timeouts, create_macgyver_tree
    from executive.trees.progress import LiveProgress
    from executive.trees.run_loop import Run
    from scorers.ranking import ScoringModels

    _check_args(args)
    config = load_robot_config(args.backend, args.config)
    world_settings = None
    if config.simulated:
        world_settings = SimWorldSettings.from_mapping(
            sim_world_settings(args, config), where="--scene/--objects"
        )
    elif args.gui:
        raise ConfigError("--gui is for the simulator (--backend sim)")
    elif args.seed is not None and args.objects is None:
        raise ConfigError("--seed lays out a random scene: give --objects N with it")
    # Before the world: a missing model is a setup error.
    served_sim = not config.simulated and (args.scene is not None or args.objects is not None)
    shape = args.shape_model or config.shape_scorers(served_sim=served_sim)
    material = "sim" if served_sim or config.backend("scio") == "sim" else "real"
    models = ScoringModels.load(shape=shape, material=material)
    out.info(f"ranking with the {shape} shape scorers and the {material} material model")
    shared = SharedResources()
    params: SegmentationParams | None = None
    capabilities: dict[str, Any] = {}
    try:
        monitoring_session = install_monitoring_session(args, shared)
        if world_settings is not None:
            session = SimSession(world_settings)
            shared.put(SHARED_KEY, session)
            if config.backend("camera") == "sim":
                world = session.world
                params = sim_segmentation_params(world.table_extent, world.table_height)
                capabilities = catalogue_capabilities(session)
        elif args.scene is not None or args.objects is not None:
            params, capabilities = served_sim_knowledge(args, config)
        if config.segmentation is not None:  # the robot configuration's own settings win
            params = config.segmentation
        if getattr(args, "capabilities", None) is not None:
            from scorers.attachment import load_capabilities

            capabilities = {**capabilities, **load_capabilities(args.capabilities)}
        install_device_session(args, config, shared)
        devices = create_devices(config.devices, shared=shared)
    except BaseException:
        shared.close()
        raise
    progress = LiveProgress(out=out)

    def events(event: RunEvent) -> None:
        progress.on_event(event)
        if on_event is not None:
            on_event(event)

    try:
        root = create_macgyver_tree(
            action=args.action,
            ranker=ScorersRanker(models=models, mode="macgyver", gripper=config.gripper),
            segmenter=make_segmenter(params, capabilities),
            max_attempts=args.max_attempts,
            scan_retries=2,
            scans_per_object=1,
            timeouts=Timeouts(),
            postpone=not args.in_rank_order,
        )
        run = Run(
            root=root,
            devices=devices,
            action=args.action,
            strategy=args.strategy,
            timeout=args.timeout,
            handle_sigint=handle_sigint,
            on_tick=progress.on_tick,
            on_event=events,
        )
        record = None if args.no_record else (args.record or default_recording_path())
        with attach_monitoring(
            run,
            robot=args.robot,
            session=monitoring_session,
            publish=not args.no_publish,
            record=record,
        ) as monitor:
            report = run.execute()
            monitor.finish(report)
        if record is not None:
            out.info(f"recorded to {record} (executive replay {record})")
        return report
    finally:
        devices.close()


class Terminated(BaseException):
    """SIGTERM outside the tick loop: unwinds the command like KeyboardInterrupt does."""


@contextlib.contextmanager
def sigterm_unwinds() -> Iterator[None]:
    """While inside (main thread only), SIGTERM raises :class:`Terminated`; the run loop
    installs its own handler (a safe abort) while the tree ticks."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def unwind(_signum: int, _frame: FrameType | None) -> None:
        raise Terminated

    previous = signal.signal(signal.SIGTERM, unwind)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous if previous is not None else signal.SIG_DFL)


def run(args: argparse.Namespace, out: Output) -> int:
    """Run, report, and return the exit code (module docstring)."""
    from executive.trees.run_loop import EXIT_TERMINATED

    try:
        with sigterm_unwinds():
            report = execute(args, out)
    except Terminated:
        sys.stderr.write("executive run: terminated (SIGTERM) while not ticking; devices closed\n")
        return EXIT_TERMINATED
    if out.json_mode:
        out.json(report.to_json())
    else:
        from executive.trees.progress import LiveProgress

        LiveProgress(out=out).summary(report)
    return report.exit_code
