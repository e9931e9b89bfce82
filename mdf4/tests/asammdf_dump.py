"""Opens an MDF file with asammdf and prints what it reads as JSON on stdout.

Used by the hil tests to cross-check the files hil writes with an independent reader:
every channel's name, unit, comment and values (the little-endian f64 bytes in hex, so
that the comparison is bit for bit), the master channel, the file comment's text and
properties, and the file history.

Usage: python3 asammdf_dump.py FILE.mf4
"""

import json
import sys

from asammdf import MDF


def main(path):
    mdf = MDF(path)
    groups = []
    for g, group in enumerate(mdf.groups):
        master = mdf.masters_db.get(g)
        channels = []
        for c, ch in enumerate(group.channels):
            sig = mdf.get(ch.name, g, c, raw=False)
            channels.append(
                {
                    "name": ch.name,
                    "unit": sig.unit,
                    "comment": sig.comment,
                    "dtype": str(sig.samples.dtype),
                    "hex": sig.samples.astype("<f8").tobytes().hex(),
                    "timestamps_hex": sig.timestamps.astype("<f8").tobytes().hex(),
                }
            )
        groups.append(
            {
                "name": group.channel_group.acq_name,
                "comment": group.channel_group.comment,
                "cycles": int(group.channel_group.cycles_nr),
                "master": group.channels[master].name if master is not None else None,
                "channels": channels,
            }
        )
    out = {
        "version": mdf.version,
        "program": mdf.identification.program_identification.decode().strip(),
        "description": mdf.header.description,
        "properties": dict(mdf.header._common_properties),
        "history": [fh.comment for fh in mdf.file_history],
        "groups": groups,
    }
    json.dump(out, sys.stdout)


if __name__ == "__main__":
    main(sys.argv[1])
