"""The bus of a running hil instance, seen from Python (iceoryx2's Python bindings).

hil's wire formats are `#[repr(C)]` structs with stable iceoryx2 type names (`hil::Frame`,
`hil::Tick`, `hil::Done`, `hil::CycleReport`); this module copies them with ctypes, opens
iceoryx2 with the instance's file prefix `iox2_<instance>_` and the service settings of
hil's own processes, and runs the cycle protocol of an `Exec` node (`run_node`).
docs/python.md describes all of it; runtime/src/frame.rs, runtime/src/bus.rs and
runtime/src/node_loop.rs are the Rust side this must agree with.
"""

import collections
import ctypes
import functools
import importlib.metadata
import json
import os
import signal
import sys
import time

IOX2_VERSION = "0.10"
"""The iceoryx2 release hil is built with (Cargo.lock); the Python bindings must match."""


def base_dir():
    """The folder of this user's instances: `$XDG_RUNTIME_DIR/hil`, else `$TMPDIR/hil-<uid>`
    (`/tmp/hil-<uid>`), as runtime/src/instance.rs chooses it."""
    xdg = os.environ.get("XDG_RUNTIME_DIR")
    if xdg and os.path.isdir(xdg):
        return os.path.join(xdg, "hil")
    return os.path.join(os.environ.get("TMPDIR") or "/tmp", f"hil-{os.getuid()}")


def instance_dir(instance):
    """The folder of a running instance (it holds `graph.json` while the instance runs)."""
    return os.path.join(base_dir(), instance)


def failure_file(instance, node, generation):
    """Where node `node` in `generation` leaves the cause of its failure for the supervisor."""
    return os.path.join(instance_dir(instance), f"failure.{node}.{generation}")


def _unusable(why):
    """Ends the process (exit 1) when the bindings are missing or of another release; a node
    of a run leaves the cause where the supervisor reports it."""
    pip = f"{sys.executable} -m pip install 'iceoryx2=={IOX2_VERSION}.*'"
    cause = f"{why}; install the matching bindings with `{pip}` (docs/python.md)"
    env = os.environ
    if "HIL_INSTANCE" in env and "HIL_NODE" in env:
        try:
            path = failure_file(
                env["HIL_INSTANCE"], env["HIL_NODE"], env.get("HIL_GENERATION", "1")
            )
            with open(path, "w", encoding="utf-8") as f:
                f.write(cause)
        except OSError:
            pass
    sys.exit(f"error: {cause}")


try:
    import iceoryx2 as iox2
except ImportError as e:
    _unusable(f"{sys.executable} cannot import iceoryx2 ({e})")
_found = importlib.metadata.version("iceoryx2")
if _found.split(".")[:2] != IOX2_VERSION.split("."):
    _unusable(f"iceoryx2 {_found} is installed, hil speaks iceoryx2 {IOX2_VERSION}")

MAX_SIGNALS = 32
"""Most signals one port carries (the length of `Frame.values`)."""
MAX_NODES = 32
"""Most nodes one graph holds (the length of the per-node arrays of a tick)."""
U64_MAX = 2**64 - 1
"""The cycle of READY/CONNECTED reports and of safe-state frames."""

# Service settings every process of an instance uses (runtime/src/bus.rs): a process that
# opens a service with other settings is refused or, creating it first, refuses the others.
BUFFER = 512
"""Samples a subscriber buffers before the oldest is overwritten."""
MAX_PORTS = MAX_NODES + 2
"""Publishers and subscribers per pub/sub service, notifiers per event service."""
MAX_SERVICE_NODES = 2 * MAX_NODES + 4
"""iceoryx2 nodes per service."""
MAX_LISTENERS = 4
"""Listeners per event service."""


class Frame(ctypes.Structure):
    """`hil::Frame`, 288 bytes: one sample of one port for one cycle (SI units)."""

    _fields_ = [
        ("cycle", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("generation", ctypes.c_uint32),
        ("flags", ctypes.c_uint32),
        ("len", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("values", ctypes.c_double * MAX_SIGNALS),
    ]
    FALLBACK = 1
    SAFE = 2

    @staticmethod
    def type_name():
        """The iceoryx2 type name the Rust side gives this struct."""
        return "hil::Frame"


class Generations(ctypes.Structure):
    """`hil::Generations`, 640 bytes: which process of each node counts, and since when."""

    _fields_ = [
        ("current", ctypes.c_uint32 * MAX_NODES),
        ("previous", ctypes.c_uint32 * MAX_NODES),
        ("since", ctypes.c_uint64 * MAX_NODES),
        ("blend", ctypes.c_uint32 * MAX_NODES),
    ]

    def active(self, node, cycle):
        """The generation of `node` (index) whose frames count in `cycle`."""
        return self.current[node] if cycle >= self.since[node] else self.previous[node]

    def blend_weight(self, node, cycle):
        """During a blend, the weight of the current generation in `cycle`; else None."""
        n, since = self.blend[node], self.since[node]
        if n > 0 and since <= cycle < since + n:
            return (cycle - since + 1) / (n + 1)
        return None


class Tick(ctypes.Structure):
    """`hil::Tick`, 680 bytes: the start of a cycle, supervisor to nodes."""

    _fields_ = [
        ("cycle", ctypes.c_uint64),
        ("t_ns", ctypes.c_uint64),
        ("deadline_ns", ctypes.c_uint64),
        ("period_ns", ctypes.c_uint64),
        ("command", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("generations", Generations),
    ]
    RUN = 0
    STOP = 1
    CONNECT = 2

    @staticmethod
    def type_name():
        """The iceoryx2 type name the Rust side gives this struct."""
        return "hil::Tick"


class Done(ctypes.Structure):
    """`hil::Done`, 56 bytes: a node's report to the supervisor."""

    _fields_ = [
        ("node", ctypes.c_uint32),
        ("generation", ctypes.c_uint32),
        ("cycle", ctypes.c_uint64),
        ("stamp_ns", ctypes.c_uint64),
        ("fallback_mask", ctypes.c_uint64),
        ("flags", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("woke_ns", ctypes.c_uint64),
        ("busy_ns", ctypes.c_uint64),
    ]
    READY = 1
    FAILED = 2
    CONNECTED = 4

    @staticmethod
    def type_name():
        """The iceoryx2 type name the Rust side gives this struct."""
        return "hil::Done"


class CycleReport(ctypes.Structure):
    """`hil::CycleReport`, 160 bytes: the supervisor's verdict on a closed cycle."""

    _fields_ = [
        ("cycle", ctypes.c_uint64),
        ("t_ns", ctypes.c_uint64),
        ("miss_mask", ctypes.c_uint64),
        ("fallback", ctypes.c_uint32),
        ("reserved", ctypes.c_uint32),
        ("generations", ctypes.c_uint32 * MAX_NODES),
    ]

    @staticmethod
    def type_name():
        """The iceoryx2 type name the Rust side gives this struct."""
        return "hil::CycleReport"


# The layouts runtime/src/frame.rs pins; a change on either side fails here at import.
for _t, _size in ((Frame, 288), (Tick, 680), (Done, 56), (CycleReport, 160)):
    assert ctypes.sizeof(_t) == _size, f"{_t.__name__} is {ctypes.sizeof(_t)} bytes"
    assert ctypes.alignment(_t) == 8
assert Frame.values.offset == 32 and Tick.generations.offset == 40
assert Done.flags.offset == 32 and CycleReport.generations.offset == 32


def now_ns():
    """CLOCK_MONOTONIC, ns (the clock of every stamp on the bus)."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def load_graph(path):
    """The resolved graph (`graph.json`) of a run."""
    with open(path, encoding="utf-8") as f:
        return json.load(f)


class Bus:
    """One process's attachment to the bus of an instance."""

    def __init__(self, instance, name):
        """Attaches iceoryx2 node `name` to `instance` (file prefix `iox2_<instance>_`)."""
        iox2.set_log_level(iox2.LogLevel.Error)
        self.instance = instance
        cfg = iox2.config.default()
        cfg.global_cfg.prefix = iox2.FileName.new(f"iox2_{instance}_")
        self.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(name))
            .config(cfg)
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )

    def _service(self, rel):
        return self.node.service_builder(iox2.ServiceName.new(f"hil/{self.instance}/{rel}"))

    def _pubsub(self, rel, t):
        return (
            self._service(rel)
            .publish_subscribe(t)
            .subscriber_max_buffer_size(BUFFER)
            .history_size(0)
            .enable_safe_overflow(True)
            .max_publishers(MAX_PORTS)
            .max_subscribers(MAX_PORTS)
            .max_nodes(MAX_SERVICE_NODES)
        )

    def publisher(self, rel, t):
        """A publisher of `t` on `hil/<instance>/<rel>` (the service is created if needed)."""
        return (
            self._pubsub(rel, t).open_or_create().publisher_builder().max_loaned_samples(4).create()
        )

    def subscriber(self, rel, t):
        """A subscriber of `t` on `hil/<instance>/<rel>` (the service is created if needed)."""
        return self._pubsub(rel, t).open_or_create().subscriber_builder().create()

    def subscriber_existing(self, rel, t):
        """A subscriber on a service a run created; an observer never creates one."""
        return self._pubsub(rel, t).open().subscriber_builder().create()

    def _event(self, who):
        return (
            self._service(f"wake/{who}")
            .event()
            .max_notifiers(MAX_PORTS)
            .max_listeners(MAX_LISTENERS)
            .max_nodes(MAX_SERVICE_NODES)
            .open_or_create()
        )

    def listener(self, who):
        """The listener of `hil/<instance>/wake/<who>`: `who` is woken through it."""
        return self._event(who).listener_builder().create()

    def notifier(self, who):
        """A notifier that wakes `who`."""
        return self._event(who).notifier_builder().create()


def drain(subscriber, t):
    """Every sample pending on `subscriber`, copied out of shared memory, oldest first."""
    out = []
    while True:
        sample = subscriber.receive()
        if sample is None:
            return out
        value = t()
        ctypes.memmove(ctypes.addressof(value), sample.payload_ptr, ctypes.sizeof(t))
        sample.delete()
        out.append(value)


def wake(notifier):
    """Wakes a process; a missing listener is not the sender's fault."""
    try:
        notifier.notify()
    except Exception:  # noqa: BLE001 - as the Rust side: errors are ignored
        pass


class Recent:
    """The last frames of one input: four cycles of up to two generations of the producer
    (during a swap the old and the new process both publish)."""

    def __init__(self):
        self.frames = []

    def put(self, f):
        """Keeps `f` unless it is a safe-state frame, which belongs to no cycle."""
        if f.flags & Frame.SAFE == 0:
            self.frames = (self.frames + [f])[-8:]

    def _find(self, cycle, generation):
        return next(
            (f for f in self.frames if f.cycle == cycle and f.generation == generation), None
        )

    def _newest(self, generation):
        mine = [f for f in self.frames if f.generation == generation]
        return max(mine, key=lambda f: f.cycle) if mine else None

    def lacks(self, need, generation):
        """Whether waiting longer can still bring the frame of cycle `need`."""
        newest = self._newest(generation)
        return self._find(need, generation) is None and (newest is None or newest.cycle < need)

    def choose(self, need, generation):
        """The frame for cycle `need`: its own, else the newest one after it (a producer
        that ran ahead of a late consumer); None when neither has come."""
        f = self._find(need, generation)
        if f is not None:
            return f
        newest = self._newest(generation)
        return newest if newest is not None and newest.cycle > need else None


class Setup:
    """What a node's factory gets: its parameters and its ports' signal names."""

    def __init__(self, info, graph):
        self.info = info
        self.graph = graph
        self.params = info.get("params", {})
        self.inputs = {i["name"]: i["signals"] for i in info["inputs"]}
        self.outputs = {o["name"]: o["signals"] for o in info["outputs"]}

    def param(self, name, default=None):
        """Numeric parameter `name` of the node's entry, or `default`."""
        return self.params.get(name, default)

    def input_signal(self, port, signal_name):
        """(port, index) of signal `signal_name` of input `port`; a wrong name fails here."""
        return port, _index(self.inputs, "input", port, signal_name)

    def output_signal(self, port, signal_name):
        """(port, index) of signal `signal_name` of output `port`; a wrong name fails here."""
        return port, _index(self.outputs, "output", port, signal_name)


def _index(ports, what, port, signal_name):
    if port not in ports:
        raise ValueError(f"the node has no {what} port `{port}` (it has {sorted(ports)})")
    if signal_name not in ports[port]:
        raise ValueError(f"{what} `{port}` has no signal `{signal_name}` (it has {ports[port]})")
    return ports[port].index(signal_name)


class Io:
    """One cycle's values: `inputs[port]` and `outputs[port]` are lists of floats in the
    order of the port's signals; `cycle` and `t` (s of model time) say which cycle, `dt` is
    the period (s), `fell_back` the input ports whose frame of the cycle did not come."""

    def __init__(self, setup, period):
        self.inputs = {p: [0.0] * len(s) for p, s in setup.inputs.items()}
        self.outputs = {p: [0.0] * len(s) for p, s in setup.outputs.items()}
        self.cycle = 0
        self.t = 0.0
        self.dt = period
        self.fell_back = set()

    def get(self, handle):
        """The value of an input signal (a handle from `Setup.input_signal`)."""
        port, i = handle
        return self.inputs[port][i]

    def set(self, handle, value):
        """Sets an output signal (a handle from `Setup.output_signal`)."""
        port, i = handle
        self.outputs[port][i] = float(value)


class _Stop(Exception):
    pass


def _die_with_parent(pid):
    """SIGTERM when the supervisor dies (the supervisor sets it before exec; set again in
    case an interpreter wrapper lost it); False when the supervisor is already gone."""
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    return pid is None or os.getppid() == pid


def run_node(make):
    """Runs a node of a hil graph whose cycle is `make(setup)`'s `cycle(io)` method (an
    object) or `make(setup)` itself (a function of `io`): the cycle protocol of an `Exec`
    node, as runtime/src/node_loop.rs runs it. Exits with 0 after a STOP, 1 after a failure
    (the cause left for the supervisor)."""
    missing = [k for k in ("HIL_INSTANCE", "HIL_GRAPH", "HIL_NODE") if k not in os.environ]
    if missing:
        print(
            f"error: {missing[0]} is not set: this program is a node of a hil graph; "
            "start it with `hil run GRAPH`",
            file=sys.stderr,
        )
        sys.exit(2)
    node = _NodeProcess()
    sys.exit(node.run(make))


class _NodeProcess:
    """The state of one Exec node process."""

    def __init__(self):
        env = os.environ
        self.instance = env["HIL_INSTANCE"]
        self.name = env["HIL_NODE"]
        self.generation = int(env.get("HIL_GENERATION", "1"))
        pid = env.get("HIL_SUPERVISOR_PID")
        self.supervisor = int(pid) if pid else None
        self.first_cycle = int(env.get("HIL_FIRST_CYCLE", "0"))
        self.graph = load_graph(os.path.join(os.path.dirname(env["HIL_GRAPH"]), "graph.json"))
        self.info = next(n for n in self.graph["nodes"] if n["name"] == self.name)
        self.lockstep = self.graph["mode"] == "lockstep"
        # graph.json may not say (it did not at first): Hold is the graphs' default.
        self.zero_fallback = str(self.graph.get("fallback", "hold")).lower() == "zero"
        self.stop = False
        self.done = None
        self.io = None
        self.last_cycle = None

    def _on_signal(self, *_):
        self.stop = True

    def leave_failure(self, cause):
        """Leaves the cause of a failure where the supervisor reports it."""
        path = failure_file(self.instance, self.name, self.generation)
        try:
            with open(path, "w", encoding="utf-8") as f:
                f.write(cause)
        except OSError:
            pass

    def report(self, cycle, stamp, flags, woke=0, busy=0, mask=0):
        """Sends a done report; wakes the supervisor in lockstep and for READY, CONNECTED and
        FAILED (in realtime it reads the cycle's reports when the cycle's time is up)."""
        d = Done(self.info["index"], self.generation, cycle, stamp, mask, flags, 0, woke, busy)
        self.done.send_copy(d)
        if flags != 0 or self.lockstep:
            wake(self.wake_supervisor)

    def run(self, make):
        """The whole life of the process; returns its exit code."""
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, self._on_signal)
        if self.info["role"] != "Compute":
            # A driver samples at the cycle start and owes its commands by the deadline;
            # this loop has neither (and the bindings' listener offers no descriptor for a
            # fine deadline wait): drivers are written in Rust.
            return self._fail(
                f"node `{self.name}` is a {self.info['role']} node; "
                "Python nodes run as compute nodes (no `driver: true`)",
                U64_MAX,
            )
        if not _die_with_parent(self.supervisor):
            print(
                f"error: the supervisor exited before node `{self.name}` started", file=sys.stderr
            )
            return 1
        try:
            self._attach()
        except Exception as e:  # noqa: BLE001 - any failure to attach ends the process
            print(f"error: node `{self.name}` cannot attach to the bus: {e!r}", file=sys.stderr)
            return 1
        try:
            setup = Setup(self.info, self.graph)
            made = make(setup)
            self.cycle_fn = getattr(made, "cycle", made)
            self.io = Io(setup, self.graph["period_ns"] * 1e-9)
        except Exception as e:  # noqa: BLE001 - the user's start-up failed
            return self._fail(f"node `{self.name}` could not start: {e}", U64_MAX)
        try:
            self._publish_safe()
            self.report(U64_MAX, now_ns(), Done.READY)
            self._cycles()
            self._publish_safe()
            return 0
        except _Stop:
            self._publish_safe()
            return 0
        except Exception as e:  # noqa: BLE001 - a failing cycle ends the run, naming the node
            return self._fail(f"node `{self.name}`: {type(e).__name__}: {e}", self.last_cycle or 0)

    def _fail(self, cause, cycle):
        print(f"error: {cause}", file=sys.stderr)
        self.leave_failure(cause)
        try:
            self.report(cycle, now_ns(), Done.FAILED)
        except Exception:  # noqa: BLE001 - the report is best effort on the way out
            pass
        return 1

    def _attach(self):
        bus = Bus(self.instance, self.name)
        self.bus = bus
        nodes = self.graph["nodes"]
        self.ins = []
        for i in self.info["inputs"]:
            s = i.get("source")
            sub = None
            if s is not None:
                sub = bus.subscriber(f"port/{nodes[s['node']]['name']}/{s['port']}", Frame)
            self.ins.append((i["name"], sub, s, Recent()))
        self.pubs = [
            (o["name"], bus.publisher(f"port/{self.name}/{o['name']}", Frame))
            for o in self.info["outputs"]
        ]
        # Recorders are not woken by data: they are driven by the cycle report or poll.
        consumers = sorted(
            {
                c
                for o in self.info["outputs"]
                for c in o["consumers"]
                if nodes[c]["role"] != "Recorder"
            }
        )
        self.wake_consumers = [bus.notifier(nodes[c]["name"]) for c in consumers]
        self.ticks = bus.subscriber("tick", Tick)
        self.listener = bus.listener(self.name)
        self.done = bus.publisher("done", Done)
        self.wake_supervisor = bus.notifier("supervisor")

    def _wait(self, ready):
        """Calls `ready()` until it is true, sleeping on the node's wake event between
        calls; raises _Stop on SIGTERM/SIGINT and when the supervisor is gone."""
        timeout = iox2.Duration.from_millis(100)
        while not ready():
            if self.stop:
                raise _Stop()
            if not self.listener.timed_wait(timeout) and self.supervisor is not None:
                if os.getppid() != self.supervisor:
                    raise RuntimeError(f"the supervisor is gone; node `{self.name}` stops")
        if self.stop:
            raise _Stop()

    def _publish(self, cycle, stamp, flags):
        for name, pub in self.pubs:
            values = self.io.outputs[name]
            f = Frame(cycle, stamp, self.generation, flags, len(values), 0)
            f.values[: len(values)] = values
            pub.send_copy(f)

    def _publish_safe(self):
        """Publishes the outputs as they stand, flagged SAFE (cycle u64::MAX): consumers of a
        cycle ignore such frames, observers see them."""
        if self.io is not None:
            self._publish(U64_MAX, now_ns(), Frame.SAFE)

    def _cycles(self):
        """Ticks until a STOP: CONNECT, then one RUN per cycle."""
        self.pending = None
        self.queue = collections.deque()
        while True:
            self._wait(self._next_tick)
            tick, self.pending = self.pending, None
            if tick.command == Tick.STOP:
                return
            if tick.command == Tick.CONNECT:
                for _, pub in self.pubs:
                    pub.update_connections()
                self.done.update_connections()
                self.report(U64_MAX, now_ns(), Done.CONNECTED)
                continue
            woke = now_ns()
            self.last_cycle = tick.cycle
            self._wait(functools.partial(self._inputs_ready, tick))
            mask = self._read_inputs(tick)
            start = now_ns()
            self.io.cycle = tick.cycle
            self.io.t = tick.t_ns * 1e-9
            self.cycle_fn(self.io)
            stamp = now_ns()
            self._publish(tick.cycle, stamp, Frame.FALLBACK if mask else 0)
            for n in self.wake_consumers:
                wake(n)
            self.report(tick.cycle, stamp, 0, woke, stamp - start, mask)

    def _next_tick(self):
        """Takes the next tick to act on: a CONNECT or STOP at once; in lockstep (no
        deadline) the next RUN of a cycle after the last one begun, in order, so that no
        cycle is skipped however late this node is; in realtime the newest such RUN (a late
        node catches up). Ticks before HIL_FIRST_CYCLE are ignored; true when there is one."""
        self.queue.extend(drain(self.ticks, Tick))
        while self.queue:
            t = self.queue.popleft()
            if t.command != Tick.RUN:
                self.pending = t
                return True
            fresh = (
                self.last_cycle is None or t.cycle > self.last_cycle
            ) and t.cycle >= self.first_cycle
            if fresh:
                self.pending = t
                if t.deadline_ns == 0:
                    return True
        return self.pending is not None

    def _inputs_ready(self, tick):
        """Drains the inputs; true when every input has its frame for `tick`'s cycle, or
        when a STOP or a later cycle's tick came (the missing inputs then fall back)."""
        ok = True
        for _, sub, src, recent in self.ins:
            if sub is None:
                continue
            for f in drain(sub, Frame):
                recent.put(f)
            need = tick.cycle - src["delay"]
            # Generation 0: the producer is down (lockstep); nothing will come.
            gen = tick.generations.active(src["node"], need) if need >= 0 else 0
            if gen != 0 and recent.lacks(need, gen):
                ok = False
        if not ok:
            # A later tick (a producer crashed, or this node is late) or a STOP ends the
            # wait: the missing inputs fall back. The tick stays queued for _next_tick.
            self.queue.extend(drain(self.ticks, Tick))
            return any(t.cycle > tick.cycle or t.command == Tick.STOP for t in self.queue)
        return ok

    def _read_inputs(self, tick):
        """Writes the inputs of `tick`'s cycle into `io.inputs` through each input's map;
        returns the mask of the inputs whose frame is missing (they keep their last values,
        or read 0 with the graph's `fallback: Zero`)."""
        gens = tick.generations
        mask = 0
        self.io.fell_back = set()
        for n, (name, sub, src, recent) in enumerate(self.ins):
            need = tick.cycle - src["delay"] if sub is not None else -1
            if need < 0:
                continue
            port = self.io.inputs[name]
            p = src["node"]
            f = recent.choose(need, gens.active(p, need))
            if f is None:
                mask |= 1 << n
                self.io.fell_back.add(name)
                if self.zero_fallback:
                    port[:] = [0.0] * len(port)
                continue
            w = gens.blend_weight(p, need)
            old = recent.choose(need, gens.previous[p]) if w is not None else None
            for j, k in enumerate(src["map"]):
                port[j] = f.values[k] if old is None else (1 - w) * old.values[k] + w * f.values[k]
        return mask
