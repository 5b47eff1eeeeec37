#!/usr/bin/python3
"""docs/runtime-table: the paper's layout from benchmark lines with known values (times in ms,
memory in brackets, parameter counts, a configuration not run), and a name count that does not
match the meshes refused."""
import json
import os
import subprocess
import sys
import tempfile
import unittest

SCRIPT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "docs", "runtime-table")


def line(faces, sa):
    models = {"poissonnet": {"parameters": 1129024, "seconds": 0.040, "peak_mb_above_inputs": 15.2},
              "poissonnet_concat": {"parameters": 1213568, "seconds": 0.0455, "peak_mb_above_inputs": 16},
              "poissonnet_ca": {"parameters": 1470336, "seconds": 1.5, "peak_mb_above_inputs": 2322.4},
              "diffusionnet": {"parameters": 469568, "seconds": 0.0062, "peak_mb_above_inputs": 3}}
    if sa:
        models["poissonnet_sa"] = {"parameters": 1193664, "seconds": 0.051, "peak_mb_above_inputs": 15}
    return {"mesh": "m%d" % faces, "faces": faces, "threads": 2, "operator_seconds": 0.08,
            "mesh_tensor_seconds": 0.006, "models": models}


class RuntimeTable(unittest.TestCase):
    def run_table(self, lines, *extra):
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "runtime.jsonl")
            with open(path, "w") as f:
                f.write("progress text the benchmark may print\n")
                for x in lines:
                    f.write(json.dumps(x) + "\n")
            return subprocess.run([sys.executable, SCRIPT, path, *extra], capture_output=True, text=True)

    def test_layout(self):
        done = self.run_table([line(2048, True), line(327680, False)], "--names", "small", "large")
        self.assertEqual(done.returncode, 0, done.stderr)
        rows = done.stdout.splitlines()
        self.assertEqual(rows[0], "| configuration | parameters | small (2,048 faces) | large (327,680 faces) |")
        self.assertIn("| PoissonNet | 1.13M | 40.0 (15) | 40.0 (15) |", rows)
        self.assertIn("| PoissonNet + SA | 1.19M | 51.0 (15) | - |", rows)
        self.assertIn("| PoissonNet, pose concatenated | 1.21M | 45.5 (16) | 45.5 (16) |", rows)
        self.assertIn("| PoissonNet + CA | 1.47M | 1,500 (2,322) | 1,500 (2,322) |", rows)
        self.assertIn("| DiffusionNet | 470k | 6.2 (3) | 6.2 (3) |", rows)
        self.assertIn("| operators, k = 128 (once per mesh) | | 86.0 | 86.0 |", rows)

    def test_names_must_match_the_meshes(self):
        done = self.run_table([line(2048, True)], "--names", "a", "b")
        self.assertNotEqual(done.returncode, 0)
        self.assertIn("2 names for 1 meshes", done.stderr)


if __name__ == "__main__":
    unittest.main()
