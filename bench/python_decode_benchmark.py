#!/usr/bin/python3
"""Decode time of a task's result array in Python: repeated float fields against packed bytes.

Builds the TaskEvent chunks the server sends for a ROWS x COLUMNS float32 array (at most 131,072
values a chunk, as server/proto_conversion.h), serialises them both ways, then times what a
client does with the bytes it receives: parse every event and assemble one numpy array. Best of
REPEATS, both encodings interleaved in one run. Prints one JSON object.

    /usr/bin/python3 bench/python_decode_benchmark.py [--rows 1000000] [--columns 16] [--repeats 3]

Run with Debian's interpreter (python3-protobuf, python3-numpy); the stubs are generated into a
temporary folder with client/python/generate-stubs.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

CHUNK_VALUES = 131072


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rows", type=int, default=1_000_000)
    p.add_argument("--columns", type=int, default=16)
    p.add_argument("--repeats", type=int, default=3)
    args = p.parse_args()
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with tempfile.TemporaryDirectory(prefix="meshattn-stubs-") as stubs:
        subprocess.run([os.path.join(root, "client/python/generate-stubs"), stubs], check=True,
                       stdout=subprocess.DEVNULL)
        sys.path.insert(0, stubs)
        from meshattn.v1 import meshattn_pb2 as pb  # imported before the folder goes
    run(args, pb)


def run(args, pb):
    rows, cols = args.rows, args.columns
    data = np.random.default_rng(1).standard_normal((rows, cols)).astype(np.float32)
    per_chunk = max(1, CHUNK_VALUES // cols)

    def events(packed):
        out = []
        for row in range(0, rows, per_chunk):
            e = pb.TaskEvent(job_id="job")
            c = e.chunk
            c.name, c.rows, c.columns, c.row_offset = "hks", rows, cols, row
            block = data[row:row + per_chunk]
            if packed:
                c.packed = block.astype("<f4").tobytes()
            else:
                c.values.extend(block.reshape(-1).tolist())
            out.append(e.SerializeToString())
        return out

    def decode(wire, packed):
        result = np.empty((rows, cols), dtype=np.float32)
        flat = result.reshape(-1)
        for bytes_ in wire:
            e = pb.TaskEvent()
            e.ParseFromString(bytes_)
            c = e.chunk
            at = c.row_offset * cols
            if packed:
                part = np.frombuffer(c.packed, dtype="<f4")
            else:
                part = np.array(c.values, dtype=np.float32)
            flat[at:at + part.size] = part
        return result

    wires = {False: events(False), True: events(True)}
    best = {False: float("inf"), True: float("inf")}
    for _ in range(args.repeats):
        for packed in (False, True):
            start = time.perf_counter()
            decoded = decode(wires[packed], packed)
            best[packed] = min(best[packed], time.perf_counter() - start)
            if not np.array_equal(decoded, data):
                raise SystemExit("decoded array differs from the original")
    print(json.dumps({
        "benchmark": "python_decode",
        "rows": rows,
        "columns": cols,
        "chunks": len(wires[True]),
        "repeated_seconds": best[False],
        "packed_seconds": best[True],
        "speedup": best[False] / best[True],
        "repeated_wire_bytes": sum(len(w) for w in wires[False]),
        "packed_wire_bytes": sum(len(w) for w in wires[True]),
    }))


if __name__ == "__main__":
    main()
