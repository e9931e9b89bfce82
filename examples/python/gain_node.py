#!/usr/bin/env python3
"""A user node in Python: reads `in.omega1`, publishes `out.y = k·omega1` (the Python twin
of examples/gain_node.rs). `hil run graphs/python_node.ron` runs it as an `Exec` node;
`pip install iceoryx2` first (docs/python.md). `--input NAME` and `--output NAME` (the
graph entry's `args`) choose other signal names."""

import argparse
import os
import sys

sys.dont_write_bytecode = True  # no __pycache__ in the repository
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from hil_peer import run_node  # noqa: E402


class Gain:
    """y = k·ω, in the same cycle."""

    def __init__(self, setup, signals):
        self.k = setup.param("k", 1.0)
        self.omega = setup.input_signal("in", signals.input)  # a wrong name fails here
        self.y = setup.output_signal("out", signals.output)

    def cycle(self, io):
        io.set(self.y, self.k * io.get(self.omega))


if __name__ == "__main__":
    p = argparse.ArgumentParser(description="k times a signal, as a node of a hil graph")
    p.add_argument("--input", default="omega1", help="signal of input port `in`")
    p.add_argument("--output", default="y", help="signal of output port `out`")
    names = p.parse_args()
    run_node(lambda setup: Gain(setup, names))
