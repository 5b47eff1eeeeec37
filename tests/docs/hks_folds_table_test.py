#!/usr/bin/python3
"""docs/hks-folds-table: per-mesh rows from fold records with known values, the paired gain and
its 95% interval, and a mesh tested in two folds refused."""
import json
import os
import subprocess
import sys
import tempfile
import unittest

SCRIPT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "docs", "hks-folds-table")


def record(folder, name, meshes):
    path = os.path.join(folder, name + ".json")
    scores = [{"label": "test " + m, "variant": m, "instance": -1, "metrics": {"psnr_db": p, "area_psnr_db": a}}
              for m, p, a in meshes]
    with open(path, "w") as f:
        json.dump({"name": name, "training": {"test_scores": scores}}, f)
    return path


class HksFoldsTable(unittest.TestCase):
    def run_table(self, paths, *extra):
        return subprocess.run([sys.executable, SCRIPT, *paths, *extra], capture_output=True, text=True)

    def test_rows_and_gain(self):
        with tempfile.TemporaryDirectory() as d:
            out = os.path.join(d, "out.json")
            paths = [record(d, "hks-fold0-sa", [("cow", 20, 21), ("elk", 18, 18)]),
                     record(d, "hks-fold1-sa", [("homer", 17, 16)]),
                     record(d, "hks-fold0-base", [("cow", 19, 20), ("elk", 16, 17)]),
                     record(d, "hks-fold1-base", [("homer", 14, 15)])]
            done = self.run_table(paths, "--baseline", "base", "--json", out)
            self.assertEqual(done.returncode, 0, done.stderr)
            with open(out) as f:
                result = json.load(f)
        self.assertIn("| homer | 1 | 14.00 | 15.00 | 17.00 | 16.00 |", done.stdout)
        self.assertIn("| mean over meshes | | 16.33 | 17.33 | 18.33 | 18.33 |", done.stdout)
        g = result["gains"][0]
        # Gains 1, 2, 3 dB: mean 2, s.d. 1, t(0.975, 2) = 4.302653.
        self.assertEqual(g["psnr_db"]["meshes"], 3)
        self.assertAlmostEqual(g["psnr_db"]["gain"], 2.0)
        self.assertAlmostEqual(g["psnr_db"]["half_width"], 4.302653 / 3 ** 0.5, places=5)
        self.assertAlmostEqual(g["area_psnr_db"]["gain"], 1.0)

    def test_a_mesh_in_two_folds_is_refused(self):
        with tempfile.TemporaryDirectory() as d:
            paths = [record(d, "hks-fold0-sa", [("cow", 20, 21)]), record(d, "hks-fold1-sa", [("cow", 18, 18)])]
            done = self.run_table(paths)
        self.assertNotEqual(done.returncode, 0)
        self.assertIn("mesh cow is tested in two folds of sa", done.stderr)


if __name__ == "__main__":
    unittest.main()
