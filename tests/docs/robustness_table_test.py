#!/usr/bin/python3
"""docs/robustness-table: paired drops and their 95% intervals from synthetic records with known
values, pairs formed by instance, and records without paired scores refused by name."""
import json
import os
import subprocess
import sys
import tempfile
import unittest

SCRIPT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "..", "docs", "robustness-table")


def record(path, name, scores, source="characters/hand/left.glb"):
    with open(path, "w") as f:
        json.dump({"name": name, "training": {"data": {"source": source}, "test_scores": scores}}, f)


def score(instance, variant, psnr, area):
    return {"label": "test %d %s" % (instance, variant), "variant": variant, "instance": instance,
            "metrics": {"psnr_db": psnr, "area_psnr_db": area}}


class RobustnessTable(unittest.TestCase):
    def run_table(self, *paths):
        with tempfile.TemporaryDirectory() as d:
            out = os.path.join(d, "rows.json")
            done = subprocess.run([sys.executable, SCRIPT, *paths, "--json", out], capture_output=True, text=True)
            self.assertEqual(done.returncode, 0, done.stderr)
            with open(out) as f:
                return done.stdout, json.load(f)["rows"]

    def test_paired_drop_and_interval(self):
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, "a.json")
            # Drops 1, 2, 3 per vertex (mean 2, s.d. 1) and 0, 0, 0 area-weighted; instance 9 has
            # no original and must not be paired.
            scores = []
            for i, (orig, coarse) in enumerate([(30, 29), (31, 29), (32, 29)]):
                scores += [score(i, "original", orig, 20), score(i, "coarsened", coarse, 20)]
            scores.append(score(9, "coarsened", 0, 0))
            record(path, "m", scores)
            text, rows = self.run_table(path)
        self.assertEqual(len(rows), 1)
        row = rows[0]
        self.assertEqual((row["model"], row["kind"], row["instances"]), ("m", "coarsened", 3))
        self.assertAlmostEqual(row["psnr_db"]["original"], 31.0)
        self.assertAlmostEqual(row["psnr_db"]["kind"], 29.0)
        self.assertAlmostEqual(row["psnr_db"]["drop"], 2.0)
        # t(0.975, 2) = 4.302653 (tables); half-width = t * s / sqrt(n) = 4.302653 / sqrt(3).
        self.assertAlmostEqual(row["psnr_db"]["half_width"], 4.302653 / 3 ** 0.5, places=5)
        self.assertAlmostEqual(row["area_psnr_db"]["drop"], 0.0)
        self.assertAlmostEqual(row["area_psnr_db"]["half_width"], 0.0)
        self.assertIn("| m | coarsened | 3 | 31.00 | 29.00 | 2.00 ± 2.48 |", text)

    def test_drops_against_a_reference_model(self):
        with tempfile.TemporaryDirectory() as d:
            a, b = os.path.join(d, "a.json"), os.path.join(d, "b.json")
            # Model a drops 2, 3, 4 dB; the reference b drops 1, 1, 1: differences 1, 2, 3.
            record(a, "a", [score(i, v, p, p) for i, (o, c) in enumerate([(30, 28), (31, 28), (32, 28)])
                            for v, p in (("original", o), ("coarsened", c))])
            record(b, "b", [score(i, v, p, p) for i in range(3) for v, p in (("original", 30), ("coarsened", 29))])
            # A model of another character is not compared with b, though it shares instance numbers.
            other = os.path.join(d, "other.json")
            record(other, "other", [score(i, v, 30, 30) for i in range(3) for v in ("original", "coarsened")],
                   source="characters/mrfixit/mrfixit.iqm")
            out = os.path.join(d, "out.json")
            done = subprocess.run([sys.executable, SCRIPT, a, b, other, "--reference", "b", "--json", out],
                                  capture_output=True, text=True)
            self.assertEqual(done.returncode, 0, done.stderr)
            with open(out) as f:
                diffs = json.load(f)["differences"]
        self.assertEqual(len(diffs), 1)
        self.assertEqual((diffs[0]["model"], diffs[0]["reference"], diffs[0]["kind"]), ("a", "b", "coarsened"))
        self.assertAlmostEqual(diffs[0]["psnr_db"]["difference"], 2.0)
        self.assertAlmostEqual(diffs[0]["psnr_db"]["half_width"], 4.302653 / 3 ** 0.5, places=5)
        self.assertIn("| a | b | coarsened | 3 | 2.00 ± 2.48 | 2.00 ± 2.48 |", done.stdout)

    def test_records_without_pairs_are_refused(self):
        with tempfile.TemporaryDirectory() as d:
            old = os.path.join(d, "old.json")
            with open(old, "w") as f:
                json.dump({"name": "old", "training": {}}, f)
            done = subprocess.run([sys.executable, SCRIPT, old], capture_output=True, text=True)
            self.assertNotEqual(done.returncode, 0)
            self.assertIn("has no test_scores", done.stderr)
            cycled = os.path.join(d, "cycled.json")
            record(cycled, "cycled", [score(0, "original", 30, 30), score(1, "coarsened", 29, 29)])
            done = subprocess.run([sys.executable, SCRIPT, cycled], capture_output=True, text=True)
            self.assertNotEqual(done.returncode, 0)
            self.assertIn("scores no instance both in the original and in another kind", done.stderr)


if __name__ == "__main__":
    unittest.main()
