#!/usr/bin/env python3
"""Reads a live port of a running hil instance and prints its values, one line per cycle.

    python3 examples/python/subscribe.py --instance NAME rig sensors [--count N] [--wait S]

The signal names come from the run's graph.json; the first line is the header (`cycle` and
the signal names), a `#` line gives the units, then one tab-separated line per frame:
the cycle and the values (shortest form that reads back to the same float). A frame in the
safe state (a node stopping or failing) is printed as a `#` line. It ends after N frames,
or when the run ends. Needs `pip install iceoryx2` (docs/python.md).
"""

import argparse
import os
import re
import sys
import time

sys.dont_write_bytecode = True  # no __pycache__ in the repository
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import hil_peer  # noqa: E402


def bad_input(message):
    """Bad input: one sentence on stderr, exit code 2."""
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def find_port(graph, node, port):
    """The output `port` of `node` in the resolved graph; bad input names what exists."""
    names = [n["name"] for n in graph["nodes"]]
    info = next((n for n in graph["nodes"] if n["name"] == node), None)
    if info is None:
        bad_input(f"argument NODE: the run has no node `{node}`; it has {', '.join(names)}")
    out = next((o for o in info["outputs"] if o["name"] == port), None)
    if out is None:
        ports = ", ".join(o["name"] for o in info["outputs"]) or "no output port"
        bad_input(f"argument PORT: node `{node}` has no output port `{port}`; it has {ports}")
    return out


def attach(instance, node, port, wait_s):
    """Waits up to `wait_s` for the instance to run and its port to exist; returns the
    port's description in graph.json and a subscriber on it."""
    graph_json = os.path.join(hil_peer.instance_dir(instance), "graph.json")
    until = time.monotonic() + wait_s
    bus = None
    while True:
        if os.path.exists(graph_json):
            try:
                graph = hil_peer.load_graph(graph_json)
            except (OSError, ValueError):
                graph = None  # being written
            if graph is not None:
                out = find_port(graph, node, port)
                bus = bus or hil_peer.Bus(instance, f"py-subscribe-{os.getpid()}")
                try:
                    return out, bus.subscriber_existing(f"port/{node}/{port}", hil_peer.Frame)
                except Exception:  # noqa: BLE001 - the service is not created yet
                    pass
        if time.monotonic() > until:
            print(
                f"error: no run of instance `{instance}` with port {node}.{port} came up "
                f"within {wait_s} s (looked for {graph_json}); "
                f"start it with `hil run GRAPH --instance {instance}`",
                file=sys.stderr,
            )
            sys.exit(1)
        time.sleep(0.01)


def main():
    """The command line."""
    p = argparse.ArgumentParser(description="Print a live port of a running hil instance.")
    p.add_argument(
        "--instance", required=True, help="the instance name of the run (hil run --instance)"
    )
    p.add_argument(
        "--count", type=int, default=0, help="stop after this many frames (0: until the run ends)"
    )
    p.add_argument(
        "--wait", type=float, default=10.0, help="seconds to wait for the run to come up"
    )
    p.add_argument("node", help="the producing node, e.g. rig")
    p.add_argument("port", help="its output port, e.g. sensors")
    a = p.parse_args()
    if not re.fullmatch(r"[A-Za-z0-9_-]{1,32}", a.instance):
        bad_input(f"argument --instance: {a.instance!r} is invalid: use 1 to 32 of A-Z a-z 0-9 _ -")
    if a.count < 0 or a.wait < 0:
        bad_input("arguments --count and --wait must be 0 or more")

    out, sub = attach(a.instance, a.node, a.port, a.wait)
    signals = out["signals"]
    units = out.get("units") or [""] * len(signals)
    print("\t".join(["cycle"] + signals))
    print("# units\t" + "\t".join(u or "-" for u in units))
    folder = hil_peer.instance_dir(a.instance)
    printed = 0
    try:
        while a.count == 0 or printed < a.count:
            frames = hil_peer.drain(sub, hil_peer.Frame)
            for f in frames:
                values = "\t".join(repr(v) for v in f.values[: f.len])
                if f.flags & hil_peer.Frame.SAFE:
                    print(f"# safe state, generation {f.generation}\t{values}")
                    continue
                print(f"{f.cycle}\t{values}")
                printed += 1
                if printed == a.count:
                    break
            sys.stdout.flush()
            if not frames:
                if not os.path.isdir(folder):
                    break  # the run ended: the supervisor removed its folder
                time.sleep(0.002)
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
