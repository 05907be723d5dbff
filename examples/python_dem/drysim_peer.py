"""The DEM side of the drysim coupling protocol (protocol/PROTOCOL.md, version 3) in Python.

Everything a DEM written in Python needs to take part in a coupled run, and nothing about the
physics: the `serve` command line, the `[coupling]` keys, the packing and its digest, the
message layouts as ctypes structures, the iceoryx2 services with their exact settings, the
wake-up events, the handshake and one call per message. `dem.py` (a bonded-sphere DEM) and
`adapters/lammps/drysim_lammps.py` (LAMMPS over MPI) are both built on it.

Use, with an engine that has the methods `run_coupling` names (dem.py's BondedAggregate, the
Yade peer's YadeAggregate):

    with DemPeer.connect(run_id, setup) as peer:   # hello, wait for Start, open ports, ready
        steps = run_coupling(peer, engine, cfg["dem"], timings)

or, message by message (the LAMMPS adapter, whose ranks share each message over MPI):

    peer = DemPeer.connect(run_id, setup)
    while (forces := peer.next_forces()) is not None:
        ...                                    # forces.values: numpy (N, 3) copy, N
        peer.send_positions(xyz)               # two-way only, before the report
        peer.send_report(header_fields, broken)
    peer.close()                               # drop ports and node explicitly

Python does not drop iceoryx2 objects at a predictable time: `close()` deletes every port,
service and the node in order; call it on every way out (the `with` form does).
"""

from __future__ import annotations

import argparse
import ctypes
import json
import os
import sys
import time
import tomllib
from dataclasses import dataclass

import iceoryx2 as iox2
import numpy as np

PROTOCOL_VERSION = 4
UNITS_SI = 0x5349
ROLE_DEM = 2
MODE_ONE_WAY, MODE_TWO_WAY = 1, 2
CMD_START, CMD_STEP, CMD_STOP = 1, 2, 3
BREAK_TENSION, BREAK_SHEAR, BREAK_UNKNOWN = 1, 2, 3

# Exit codes of PROTOCOL.md section 1.
EXIT_FAILURE, EXIT_USAGE, EXIT_CONFIG, EXIT_INPUT = 1, 2, 3, 4
EXIT_PROTOCOL, EXIT_TIMEOUT, EXIT_INTERRUPTED = 5, 6, 130

# Longest sleep on the wake-up listener between liveness checks (s), as the Rust peers.
WAIT_TICK_S = 0.05
# A peer gives up by itself after this many step timeouts without a message.
IDLE_FACTOR = 4.0


class PeerError(Exception):
    """A reason to stop, with the exit code it maps to."""

    def __init__(self, message: str, code: int):
        super().__init__(message)
        self.code = code


# ---------------------------------------------------------------------------------------------
# Messages (PROTOCOL.md section 4). ctypes gives natural alignment, like #[repr(C)].


class Hello(ctypes.Structure):
    _fields_ = [
        ("protocol_version", ctypes.c_uint32),
        ("role", ctypes.c_uint32),
        ("process_id", ctypes.c_uint32),
        ("coupling_mode", ctypes.c_uint32),
        ("particle_count", ctypes.c_uint64),
        ("packing_digest", ctypes.c_uint64),
        ("bond_count", ctypes.c_uint64),
        ("units", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
    ]

    @staticmethod
    def type_name() -> str:
        return "drysim.Hello"


class Control(ctypes.Structure):
    _fields_ = [
        ("command", ctypes.c_uint32),
        ("coupling_mode", ctypes.c_uint32),
        ("coupling_step", ctypes.c_uint64),
        ("particle_count", ctypes.c_uint64),
        ("bond_count", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "drysim.Control"


class Ready(ctypes.Structure):
    _fields_ = [("role", ctypes.c_uint32), ("reserved", ctypes.c_uint32)]

    @staticmethod
    def type_name() -> str:
        return "drysim.Ready"


class ForceHeader(ctypes.Structure):
    _fields_ = [
        ("coupling_step", ctypes.c_uint64),
        ("drying_step", ctypes.c_uint64),
        ("time_s", ctypes.c_double),
        ("saturation", ctypes.c_double),
        ("particle_count", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        return "drysim.ForceHeader"


class PositionHeader(ctypes.Structure):
    _fields_ = [("coupling_step", ctypes.c_uint64), ("particle_count", ctypes.c_uint64)]

    @staticmethod
    def type_name() -> str:
        return "drysim.PositionHeader"


class DemReportHeader(ctypes.Structure):
    _fields_ = [
        ("coupling_step", ctypes.c_uint64),
        ("iterations", ctypes.c_uint64),
        ("converged", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("unbalanced_force_ratio", ctypes.c_double),
        ("max_bond_utilisation", ctypes.c_double),
        ("intact_bonds", ctypes.c_uint64),
        ("weakest_bond_strength_n", ctypes.c_double),
    ]

    @staticmethod
    def type_name() -> str:
        return "drysim.DemReportHeader"


class BondBreak(ctypes.Structure):
    _fields_ = [
        ("bond_id", ctypes.c_uint64),
        ("particles", ctypes.c_uint64 * 2),
        ("mode", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("position", ctypes.c_double * 3),
    ]

    @staticmethod
    def type_name() -> str:
        return "drysim.BondBreak"


assert [ctypes.sizeof(t) for t in (Hello, Control, Ready, ForceHeader, PositionHeader)] == [
    48, 32, 8, 40, 16
]
assert ctypes.sizeof(DemReportHeader) == 56 and ctypes.sizeof(BondBreak) == 56


@dataclass
class Broken:
    """One bond broken in a step (an element of the dem-report slice)."""

    bond_id: int
    particles: tuple[int, int]
    mode: int  # BREAK_TENSION, BREAK_SHEAR or BREAK_UNKNOWN
    position: tuple[float, float, float]


@dataclass
class Report:
    """The fields of DemReportHeader a DEM fills (coupling_step is set by the peer).

    A DEM without relaxation sends iterations 0, converged 1, xi 0, utilisation 0."""

    iterations: int
    converged: bool
    unbalanced_force_ratio: float
    max_bond_utilisation: float
    intact_bonds: int
    weakest_bond_strength_n: float  # +inf without bonds


# ---------------------------------------------------------------------------------------------
# Command line, config, packing (PROTOCOL.md sections 1 and 7).


def serve_arguments(argv: list[str], description: str, extra=None) -> argparse.Namespace:
    """Parses `[own options] serve --run-id ID --config FILE --packing FILE --work-dir DIR`.

    Bad command lines exit with 2 (argparse's own code, PROTOCOL.md's USAGE)."""
    parser = argparse.ArgumentParser(description=description)
    if extra is not None:
        extra(parser)
    sub = parser.add_subparsers(dest="command", required=True)
    serve = sub.add_parser("serve", help="serve one coupled run (started by the orchestrator)")
    serve.add_argument("--run-id", required=True)
    serve.add_argument("--config", required=True)
    serve.add_argument("--packing", required=True)
    serve.add_argument("--work-dir", required=True)
    return parser.parse_args(argv)


# Defaults of the [coupling] keys a peer reads (protocol/src/config/coupling.rs).
COUPLING_DEFAULTS = {"mode": "one-way", "startup_timeout_s": 30.0, "step_timeout_s": 60.0}
# Defaults of the [dem] keys (run-config/src/dem.rs); a DEM reads the ones it uses. The
# orchestrator's config file holds every key; these fill in for a config written by hand.
DEM_DEFAULTS = {
    "young_modulus": 30e9,
    "stiffness_ratio": 0.2,
    "tensile_strength": 4e6,
    "cohesion": 40e6,
    "friction_angle_deg": 30.0,
    "local_damping": 0.2,
    "unbalanced_force_tolerance": 0.01,
    "max_iterations": 200_000,
    "check_interval": 10,
    "follow_cascades": True,
    "contact_after_break": "reformed",
    "bond_detection_factor": 1.0,
    "strength_scale": 1.0,
    "force_scale": 1.0,
    "first_load_increments": 300,
    "density": 2500.0,
    "density_scaling": True,
    "time_step_safety": 0.5,
    "neighbour_skin": 0.2,
}
OUTPUT_DEFAULTS = {"vtk_saturation_interval": 0.1, "vtk": True, "plots": True}


def read_config(path: str) -> dict:
    """The run config with the defaults of the sections a DEM uses filled in.

    The orchestrator has already validated the file (unknown keys, ranges); this only reads."""
    try:
        with open(path, "rb") as f:
            raw = tomllib.load(f)
    except (OSError, tomllib.TOMLDecodeError) as e:
        raise PeerError(f"cannot read config {path}: {e}", EXIT_CONFIG) from e
    cfg = dict(raw)
    for section, defaults in (
        ("coupling", COUPLING_DEFAULTS),
        ("dem", DEM_DEFAULTS),
        ("output", OUTPUT_DEFAULTS),
    ):
        cfg[section] = {**defaults, **raw.get(section, {})}
    if cfg["coupling"]["mode"] not in ("one-way", "two-way"):
        raise PeerError(f"[coupling] mode = {cfg['coupling']['mode']!r}", EXIT_CONFIG)
    return cfg


def read_packing(path: str) -> tuple[np.ndarray, np.ndarray]:
    """Centres (N, 3) and radii (N,) of `id,x,y,z,radius` (ids 0, 1, ... in order)."""
    try:
        with open(path) as f:
            lines = f.read().splitlines()
    except OSError as e:
        raise PeerError(f"cannot read packing {path}: {e}", EXIT_INPUT) from e
    if not lines or lines[0].strip() != "id,x,y,z,radius":
        raise PeerError(f"{path}: header must be id,x,y,z,radius", EXIT_INPUT)
    rows = []
    for k, line in enumerate(lines[1:], start=2):
        fields = line.split(",")
        try:
            if len(fields) != 5 or int(fields[0]) != k - 2:
                raise ValueError("expected id,x,y,z,radius with ids 0, 1, 2, ...")
            row = [float(v) for v in fields[1:]]  # Python's float() rounds correctly
        except ValueError as e:
            raise PeerError(f"{path} line {k}: {e}", EXIT_INPUT) from e
        if not all(np.isfinite(row)) or row[3] <= 0.0:
            raise PeerError(f"{path} line {k}: non-finite value or radius <= 0", EXIT_INPUT)
        rows.append(row)
    if not rows:
        raise PeerError(f"{path}: no spheres", EXIT_INPUT)
    data = np.array(rows, dtype=np.float64)
    return data[:, :3].copy(), data[:, 3].copy()


def packing_digest(centres: np.ndarray, radii: np.ndarray) -> int:
    """FNV-1a 64 over the little-endian bytes of x, y, z, r of every sphere (section 7)."""
    h = 0xCBF29CE484222325
    data = np.column_stack([centres, radii]).astype("<f8").tobytes()
    for b in data:
        h = ((h ^ b) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


# ---------------------------------------------------------------------------------------------
# iceoryx2 (PROTOCOL.md sections 2 and 3).

# (publishers, subscribers, subscriber buffer) per channel; every other setting is common.
CHANNELS = {
    "hello": (2, 1, 2),
    "control": (1, 2, 2),
    "ready": (2, 1, 2),
    "forces": (1, 1, 1),
    "positions": (1, 1, 1),
    "dem-report": (1, 1, 2),
}


@dataclass
class Setup:
    """What the DEM announces and how long it waits."""

    particle_count: int
    packing_digest: int
    bond_count: int
    coupling_mode: int  # MODE_ONE_WAY or MODE_TWO_WAY, from [coupling] mode
    startup_timeout_s: float
    idle_timeout_s: float

    @staticmethod
    def from_config(cfg: dict, centres, radii, bond_count: int) -> "Setup":
        coupling = cfg["coupling"]
        return Setup(
            particle_count=len(radii),
            packing_digest=packing_digest(centres, radii),
            bond_count=bond_count,
            coupling_mode=MODE_TWO_WAY if coupling["mode"] == "two-way" else MODE_ONE_WAY,
            startup_timeout_s=float(coupling["startup_timeout_s"]),
            idle_timeout_s=float(coupling["step_timeout_s"]) * IDLE_FACTOR,
        )


class Forces:
    """One validated forces sample, copied out of shared memory and released."""

    def __init__(self, header: ForceHeader, values: np.ndarray):
        self.coupling_step = int(header.coupling_step)
        self.drying_step = int(header.drying_step)
        self.time_s = float(header.time_s)
        self.saturation = float(header.saturation)
        self.values = values  # (N, 3), newtons, indexed by particle id


class DemPeer:
    """The DEM's ports for one run. Build with `DemPeer.connect`, end with `close`."""

    def __init__(self, run_id: str, setup: Setup, parent_pid: int | None = None):
        if not (
            0 < len(run_id) <= 40 and all(c.isascii() and (c.isalnum() or c in "-_") for c in run_id)
        ):
            raise PeerError(f"invalid run id {run_id!r}", EXIT_USAGE)
        self.run_id = run_id
        self.setup = setup
        # The orchestrator is our parent unless a wrapper (mpirun) sits in between: then the
        # wrapper passes the orchestrator's pid and we watch that process instead.
        self.parent_pid = parent_pid
        self.initial_ppid = os.getppid()
        self._ports: list = []  # every iceoryx2 object, deleted in reverse order by close()
        self.next_step = 0
        config = iox2.config.default()
        config.global_cfg.prefix = iox2.FileName.new(f"ds_{run_id}_")
        self.node = (
            iox2.NodeBuilder.new()
            .config(config)
            .name(iox2.NodeName.new("dem-proc"))
            .signal_handling_mode(iox2.SignalHandlingMode.HandleTerminationRequests)
            .create(iox2.ServiceType.Ipc)
        )
        self.listener = self._keep(self._wake("dem-proc").listener_builder().create())
        self.notifiers: dict[str, object] = {}

    # -- plumbing ------------------------------------------------------------------------

    def _keep(self, obj):
        self._ports.append(obj)
        return obj

    def _wake(self, process: str):
        service = (
            self.node.service_builder(iox2.ServiceName.new(f"drysim/{self.run_id}/wake/{process}"))
            .event()
            .max_notifiers(4)
            .max_listeners(1)
            .max_nodes(4)
            .event_id_max_value(8)
            .open_or_create()
        )
        return self._keep(service)

    def _notifier(self, process: str):
        if process not in self.notifiers:
            self.notifiers[process] = self._keep(self._wake(process).notifier_builder().create())
        return self.notifiers[process]

    def _service(self, channel: str, payload, header=None):
        pubs, subs, buffer = CHANNELS[channel]
        builder = self.node.service_builder(
            iox2.ServiceName.new(f"drysim/{self.run_id}/{channel}")
        ).publish_subscribe(payload)
        if header is not None:
            builder = builder.user_header(header)
        service = (
            builder.max_publishers(pubs)
            .max_subscribers(subs)
            .subscriber_max_buffer_size(buffer)
            .subscriber_max_borrowed_samples(1)
            .history_size(0)
            .max_nodes(4)
            .enable_safe_overflow(True)
            .open_or_create()
        )
        return self._keep(service), buffer

    def _publisher(self, channel: str, payload, header=None, max_len: int | None = None):
        service, _ = self._service(channel, payload, header)
        builder = service.publisher_builder().max_loaned_samples(1)
        if max_len is not None:
            builder = builder.initial_max_slice_len(max(max_len, 1))
        return self._keep(builder.create())

    def _subscriber(self, channel: str, payload, header=None):
        service, buffer = self._service(channel, payload, header)
        return self._keep(service.subscriber_builder().buffer_size(buffer).create())

    def _check_alive(self) -> None:
        """Raises when a termination signal arrived or the orchestrator is gone."""
        try:
            self.node.wait(iox2.Duration.from_secs(0))
        except iox2.NodeWaitFailure as e:
            raise PeerError("interrupted by a termination signal", EXIT_INTERRUPTED) from e
        if self.parent_pid is not None:
            try:
                os.kill(self.parent_pid, 0)
            except ProcessLookupError as e:
                raise PeerError("the orchestrator is gone", EXIT_FAILURE) from e
        elif os.getppid() != self.initial_ppid:
            raise PeerError("the orchestrator (parent process) is gone", EXIT_FAILURE)

    def _wait_for(self, what: str, timeout_s: float, poll):
        """Calls `poll` until it returns something; sleeps on the wake-up listener between
        polls (no busy spinning) and checks liveness at least every WAIT_TICK_S."""
        deadline = time.monotonic() + timeout_s
        while True:
            value = poll()
            if value is not None:
                return value
            self._check_alive()
            left = deadline - time.monotonic()
            if left <= 0:
                raise PeerError(f"timed out after {timeout_s} s waiting for {what}", EXIT_TIMEOUT)
            try:
                self.listener.timed_wait(iox2.Duration.from_secs_f64(min(left, WAIT_TICK_S)))
            except iox2.ListenerWaitError:
                pass  # a signal interrupted the wait: _check_alive tells which

    def _send(self, publisher, value, to: str) -> None:
        publisher.send_copy(value)
        self._notifier(to).notify()

    # -- the exchange ----------------------------------------------------------------------

    @staticmethod
    def connect(run_id: str, setup: Setup, parent_pid: int | None = None) -> "DemPeer":
        """Hello, Start, data ports, Ready (PROTOCOL.md section 9, steps 2 and 3)."""
        peer = DemPeer(run_id, setup, parent_pid)
        try:
            peer._handshake()
        except BaseException:
            peer.close()
            raise
        return peer

    def _handshake(self) -> None:
        s = self.setup
        self.control = self._subscriber("control", Control)
        self.hello = self._publisher("hello", Hello)
        hello = Hello(
            protocol_version=PROTOCOL_VERSION,
            role=ROLE_DEM,
            process_id=os.getpid(),
            coupling_mode=s.coupling_mode,
            particle_count=s.particle_count,
            packing_digest=s.packing_digest,
            bond_count=s.bond_count,
            units=UNITS_SI,
            reserved=0,
        )
        self._send(self.hello, hello, "orchestrator")
        start = self._wait_for("the orchestrator's Start", s.startup_timeout_s, self._control)
        if start.command == CMD_STOP:
            raise PeerError("the orchestrator stopped the run during the handshake", EXIT_PROTOCOL)
        if start.command != CMD_START:
            raise PeerError(f"expected Start, got command {start.command}", EXIT_PROTOCOL)
        if start.particle_count != s.particle_count:
            raise PeerError(
                f"control: particle_count = {start.particle_count}, expected {s.particle_count}",
                EXIT_PROTOCOL,
            )
        self.two_way = start.coupling_mode == MODE_TWO_WAY
        self.bond_count = int(start.bond_count)
        n3 = 3 * s.particle_count
        self.forces = self._subscriber("forces", iox2.Slice[ctypes.c_double], ForceHeader)
        self.positions = (
            self._publisher("positions", iox2.Slice[ctypes.c_double], PositionHeader, n3)
            if self.two_way
            else None
        )
        self.report = self._publisher(
            "dem-report", iox2.Slice[BondBreak], DemReportHeader, self.bond_count
        )
        self.ready = self._publisher("ready", Ready)
        self._send(self.ready, Ready(role=ROLE_DEM, reserved=0), "orchestrator")

    def _control(self):
        sample = self.control.receive()
        if sample is None:
            return None
        value = Control.from_buffer_copy(sample.payload().contents)
        sample.delete()
        return value

    def next_forces(self) -> Forces | None:
        """The next step's forces, validated and copied (the sample is released before this
        returns), or None when the orchestrator sent Stop."""
        n = self.setup.particle_count
        step = self.next_step

        def poll():
            sample = self.forces.receive()
            if sample is not None:
                return sample
            while (control := self._control()) is not None:
                if control.command == CMD_STOP:
                    return "stop"
            return None

        got = self._wait_for(f"pnm-proc forces of coupling step {step}", self.setup.idle_timeout_s, poll)
        if isinstance(got, str):
            return None
        header = ForceHeader.from_buffer_copy(got.user_header().contents)
        length = got.header.number_of_elements  # Slice.len() returns bytes in 0.10
        try:
            if header.coupling_step != step:
                raise PeerError(
                    f"forces: expected coupling step {step}, received step {header.coupling_step} "
                    "(lost, repeated or reordered)",
                    EXIT_PROTOCOL,
                )
            if header.particle_count != n or length != 3 * n:
                raise PeerError(
                    f"forces of coupling step {step}: {length} values / particle_count "
                    f"{header.particle_count}, handshake announced {n} particles x 3",
                    EXIT_PROTOCOL,
                )
            view = np.ctypeslib.as_array(
                (ctypes.c_double * length).from_address(got.payload().as_ptr())
            )
            values = view.reshape(n, 3).copy()
        finally:
            got.delete()  # release the shared-memory sample before the (long) relaxation
        bad = np.argwhere(~np.isfinite(values))
        if len(bad):
            p, c = bad[0]
            raise PeerError(
                f"forces of coupling step {step}: particle {p} component {c} is {values[p, c]} "
                "(not finite)",
                EXIT_PROTOCOL,
            )
        return Forces(header, values)

    def send_positions(self, centres: np.ndarray) -> None:
        """Two-way only: absolute centres (N, 3) in metres, before the report."""
        n = self.setup.particle_count
        sample = self.positions.loan_slice_uninit(3 * n)
        out = np.ctypeslib.as_array(
            (ctypes.c_double * (3 * n)).from_address(sample.payload().as_ptr())
        )
        out[:] = np.ascontiguousarray(centres, dtype=np.float64).reshape(-1)
        header = sample.user_header().contents
        header.coupling_step = self.next_step
        header.particle_count = n
        sample.assume_init().send()
        self._notifier("pnm-proc").notify()

    def send_report(self, report: Report, broken: list[Broken]) -> None:
        """The step report with the bonds broken in this step; moves on to the next step."""
        sample = self.report.loan_slice_uninit(len(broken))
        if broken:
            out = (BondBreak * len(broken)).from_address(sample.payload().as_ptr())
            for slot, b in zip(out, broken):
                lo, hi = sorted(b.particles)
                slot.bond_id = b.bond_id
                slot.particles[0], slot.particles[1] = lo, hi
                slot.mode = b.mode
                slot.reserved = 0
                slot.position[0], slot.position[1], slot.position[2] = b.position
        header = sample.user_header().contents
        header.coupling_step = self.next_step
        header.iterations = report.iterations
        header.converged = 1 if report.converged else 0
        header.reserved = 0
        header.unbalanced_force_ratio = report.unbalanced_force_ratio
        header.max_bond_utilisation = report.max_bond_utilisation
        header.intact_bonds = report.intact_bonds
        header.weakest_bond_strength_n = report.weakest_bond_strength_n
        sample.assume_init().send()
        self._notifier("orchestrator").notify()
        self.next_step += 1

    def send_relaxation(self, outcome, bond_pairs, intact_bonds: int, weakest: float) -> None:
        """send_report for the outcome of relax_ramped (iterations, converged, xi, largest bond
        utilisation, broken (bond, mode, position) triples), each broken bond named with its
        two particles from `bond_pairs` (bond id -> pair)."""
        iterations, converged, xi, util, broken = outcome
        events = [
            Broken(k, tuple(int(p) for p in bond_pairs[k]), mode, at) for k, mode, at in broken
        ]
        self.send_report(
            Report(
                iterations=iterations,
                converged=converged,
                unbalanced_force_ratio=xi,
                max_bond_utilisation=util,
                intact_bonds=intact_bonds,
                weakest_bond_strength_n=weakest,
            ),
            events,
        )

    def close(self) -> None:
        """Deletes every port and service, then the node (Python would do it late or never)."""
        for obj in reversed(self._ports):
            delete = getattr(obj, "delete", None)
            if delete is not None:
                delete()
        self._ports.clear()
        self.notifiers.clear()
        self.node = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False


def relaxation_converged(
    xi: float,
    mean_resultant: float,
    dem: dict,
    force_scale_reached: float,
    bond_broke: bool,
) -> bool:
    """dem-proc's stopping rule at a check (docs/dem.md "Convergence", "Cascades"): xi below
    `unbalanced_force_tolerance`, or the mean unbalanced force below that tolerance x the mean
    interaction force at the end of the last converged relaxation — the second not with
    `follow_cascades` once a bond broke in this relaxation (the load it shed is still on its
    way, so the last equilibrium's force scale says nothing then)."""
    tol = dem["unbalanced_force_tolerance"]
    if xi < tol:
        return True
    if dem["follow_cascades"] and bond_broke:
        return False
    return mean_resultant < tol * force_scale_reached


def run_coupling(peer: DemPeer, engine, dem: dict, timings: dict) -> int:
    """The DEM's side of every coupling step (PROTOCOL.md section 5) until the orchestrator
    stops the run; returns the number of steps served.

    Per step: the capillary forces (times `[dem] force_scale`) become the engine's external
    load, the first one of the run ramped from zero as dem-proc does (`first_load_increments`),
    the engine relaxes, then the positions (two-way) and the report go back. `engine` provides
    `apply_load(forces (N, 3), N)` (sets, does not accumulate), `relax()` (relax_ramped's
    tuple), `positions()` ((N, 3), m), `bond_pairs` (bond id -> particle pair),
    `intact_count()` and `weakest` (smallest F_n,max, N). Seconds spent waiting for and sending
    messages add to `timings["exchange"]`, in the relaxations to `timings["relax"]`."""
    steps = 0
    while True:
        t = time.perf_counter()
        forces = peer.next_forces()
        timings["exchange"] += time.perf_counter() - t
        if forces is None:
            return steps
        t = time.perf_counter()
        increments = dem["first_load_increments"] if steps == 0 else 1
        outcome = relax_ramped(
            forces.values,
            increments,
            lambda f: engine.apply_load(f * dem["force_scale"]),
            engine.relax,
        )
        timings["relax"] += time.perf_counter() - t
        t = time.perf_counter()
        if peer.two_way:
            peer.send_positions(engine.positions())
        peer.send_relaxation(outcome, engine.bond_pairs, engine.intact_count(), engine.weakest)
        timings["exchange"] += time.perf_counter() - t
        steps += 1


def write_run_files(work_dir: str, positions: np.ndarray, timings: dict) -> None:
    """What every peer leaves in its work directory after the run (not part of the protocol):
    `positions.csv`, the final centres for comparing engines, and `timings.json`, seconds per
    phase (the orchestrator reads it for the run's timing breakdown)."""
    write_positions(os.path.join(work_dir, "positions.csv"), positions)
    tmp = os.path.join(work_dir, "timings.json.tmp")
    with open(tmp, "w") as f:
        json.dump(timings, f, indent=2)
    os.replace(tmp, os.path.join(work_dir, "timings.json"))


def relax_ramped(forces, increments: int, apply, relax):
    """The first load of a run raised from zero, as dem-proc does ([dem] first_load_increments;
    docs/dem.md, "The first load"): `apply(k / increments x forces)` then `relax()` for k = 1 ..
    increments (the last exactly `forces`; increments = 1 is one jump). `relax()` returns
    (iterations, converged, xi, max utilisation, broken list); the result sums the iterations
    and the broken bonds, is converged when every increment converged, keeps the largest
    utilisation and the last xi."""
    iterations, converged, xi, util, broken = 0, True, 0.0, 0.0, []
    for k in range(1, increments + 1):
        apply(forces if k == increments else forces * (k / increments))
        it, conv, xi, u, br = relax()
        iterations += it
        converged = converged and conv
        util = max(util, u)
        broken.extend(br)
    return iterations, converged, xi, util, broken


def write_positions(path: str, centres: np.ndarray) -> None:
    """`id,x,y,z` (m) with the shortest text that reads back as the same doubles; written to a
    temporary name and renamed."""
    tmp = path + ".tmp"
    with open(tmp, "w") as f:
        f.write("id,x,y,z\n")
        for i, (x, y, z) in enumerate(centres.tolist()):
            f.write(f"{i},{x!r},{y!r},{z!r}\n")
    os.replace(tmp, path)


def fail(message: str, code: int) -> int:
    """One line on standard error (the orchestrator quotes it) and the exit code."""
    print(f"ERROR {message}", file=sys.stderr, flush=True)
    return code

