#!/usr/bin/env python3
"""`hybridmap upload` does not trust its inputs (issue 22), through the real hybridmapd on
127.0.0.1 with a temporary SQLite file: stray points far outside a scan are removed before it is
quantised (and said so), a quantisation the server would refuse and a point 1e30 m away are usage
errors (exit 2) before anything is sent, a PCD of random bytes is exit 2, and `--skip-bad` leaves a
bad file out, uploads the rest and lists what it left out.

Usage: upload_input_test.py --cli-bin build/cli/hybridmap --server-bin build/server/hybridmapd
"""
import json
import os
import random
import subprocess
import tempfile
import unittest

import daemon_fixture

ARGS = None


def run(argv, timeout=120):
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout)


def write_pcd(path, points):
    with open(path, "w") as f:
        f.write("# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n")
        f.write("WIDTH %d\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS %d\nDATA ascii\n"
                % (len(points), len(points)))
        for p in points:
            f.write("%r %r %r\n" % p)


def box(n, size_m, seed):
    rng = random.Random(seed)
    return [(rng.uniform(0, size_m), rng.uniform(0, size_m), rng.uniform(0, 2.0))
            for _ in range(n)]


def write_run(directory, scans):
    """A run directory: one PCD per list of points, poses 0.3 m apart, stamps 1 s apart."""
    os.makedirs(directory)
    with open(os.path.join(directory, "poses.txt"), "w") as poses:
        for i, points in enumerate(scans):
            if points is None:  # random bytes instead of a PCD
                with open(os.path.join(directory, "scan_%04d.pcd" % i), "wb") as f:
                    f.write(random.Random(i).randbytes(4000))
            else:
                write_pcd(os.path.join(directory, "scan_%04d.pcd" % i), points)
            poses.write("%d.0 %r 0 0 0 0 0 1\n" % (i + 1, 0.3 * i))


class UploadInputTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.TemporaryDirectory()
        cls.env = {k: v for k, v in os.environ.items() if not k.startswith("HYBRIDMAP_")}
        cls.server, cls.address = daemon_fixture.start_daemon(ARGS.server_bin, cls.tmp.name,
                                                              cls.env)
        cls.maps = 0

    @classmethod
    def tearDownClass(cls):
        cls.server.terminate()
        cls.server.wait(timeout=30)
        cls.tmp.cleanup()

    def new_map(self):
        UploadInputTest.maps += 1
        name = "m%d" % UploadInputTest.maps
        result = run([ARGS.cli_bin, "map", "create", "--server", self.address, name])
        self.assertEqual(result.returncode, 0, result.stderr)
        return name

    def upload(self, map_name, directory, *extra):
        return run([ARGS.cli_bin, "upload", "--server", self.address, "--map", map_name,
                    "--robot", "r1"] + list(extra) + [directory])

    def map_info(self, map_name):
        result = run([ARGS.cli_bin, "map", "info", "--server", self.address, map_name, "--json"])
        self.assertEqual(result.returncode, 0, result.stderr)
        return json.loads(result.stdout)

    def test_stray_points_are_removed_before_quantisation_and_said(self):
        points = box(25000, 5.0, 1) + [(10000.0, 0.0, 0.0), (0.0, -10000.0, 1.0),
                                       (3.0, 3.0, 10000.0)]
        directory = os.path.join(self.tmp.name, "strays")
        write_run(directory, [points])
        name = self.new_map()
        result = self.upload(name, directory)
        self.assertEqual(result.returncode, 0, result.stdout + result.stderr)
        self.assertIn("removed 3 stray points from 1 scans before quantising them (up to 9995 m "
                      "outside the rest of their scan; --keep-outliers keeps them)", result.stdout)
        self.assertEqual(self.map_info(name)["points"], 25000)
        # --keep-outliers keeps them: at 14 bits over 20 km the frame is mush the server would
        # refuse as implausible (before, it did: "payload claims 25003 points but its 798 bytes
        # can hold at most 6384"), said before anything is sent; 24 bits hold it.
        result = self.upload(name, directory, "--keep-outliers", "--session", "r1.all")
        self.assertEqual(result.returncode, 2, result.stdout + result.stderr)
        self.assertIn("error: scan seq 1 (scan_0000.pcd): its encoding at 14 quantisation bits "
                      "would be refused by the server (payload claims 25003 points but its ",
                      result.stderr)
        self.assertIn("): use more quantisation bits", result.stderr)
        result = self.upload(name, directory, "--keep-outliers", "--session", "r1.all",
                             "--quantization-bits", "24")
        self.assertEqual(result.returncode, 0, result.stdout + result.stderr)
        self.assertNotIn("stray points", result.stdout)
        self.assertEqual(self.map_info(name)["points"], 25000 + 25003)

    def test_too_few_quantisation_bits_are_a_usage_error(self):
        directory = os.path.join(self.tmp.name, "bits")
        write_run(directory, [box(25000, 5.0, 2)])
        name = self.new_map()
        for bits in ("1", "4", "7"):
            result = self.upload(name, directory, "--quantization-bits", bits)
            self.assertEqual(result.returncode, 2, (bits, result.stdout, result.stderr))
            self.assertIn("--quantization-bits: Value %s not in range 8 to 30" % bits,
                          result.stderr)
        self.assertEqual(self.map_info(name)["scans"], 0)
        result = self.upload(name, directory, "--quantization-bits", "8")
        self.assertEqual(result.returncode, 0, result.stdout + result.stderr)

    def test_a_point_at_1e30_metres_is_a_usage_error(self):
        directory = os.path.join(self.tmp.name, "far")
        write_run(directory, [box(500, 5.0, 3)[:-1] + [(1e30, 0.0, 0.0)]])
        name = self.new_map()
        result = self.upload(name, directory)
        self.assertEqual(result.returncode, 2, result.stdout + result.stderr)
        self.assertIn("error: scan seq 1 (scan_0000.pcd): point 499 at (1e+30, 0, 0) is more than "
                      "100000 m from the sensor: not a measurement in metres", result.stderr)
        self.assertEqual(self.map_info(name)["scans"], 0)

    def test_a_pcd_of_random_bytes_is_bad_input(self):
        directory = os.path.join(self.tmp.name, "random")
        write_run(directory, [box(2000, 5.0, 4), None, box(2000, 5.0, 5)])
        name = self.new_map()
        result = self.upload(name, directory)
        self.assertEqual(result.returncode, 2, result.stdout + result.stderr)
        self.assertIn("error: scan seq 2: ", result.stderr)
        self.assertIn("scan_0001.pcd: not a readable scan file", result.stderr)
        self.assertEqual(self.map_info(name)["scans"], 1)

    def test_a_simulated_runs_sensor_is_uploaded_as_its_kind(self):
        # Before, the frames of `simulate --sensor sr4000` went up as unspecified unless --sensor
        # was given, and the server registered them with the stop-and-scan scanner's options.
        directory = os.path.join(self.tmp.name, "camera")
        result = run([ARGS.cli_bin, "simulate", "--sensor", "sr4000", "--frames", "3", "--out",
                      directory], timeout=300)
        self.assertEqual(result.returncode, 0, result.stdout + result.stderr)
        name = self.new_map()
        result = self.upload(name, directory)
        self.assertEqual(result.returncode, 0, result.stdout + result.stderr)
        self.assertIn("simulation.json says the sensor is sr4000: uploading with --sensor sr4000",
                      result.stdout)
        for sensor, count in (("sr4000", 3), ("unspecified", 0)):
            poses = run([ARGS.cli_bin, "map", "trajectory", "--server", self.address, name,
                         "--sensor", sensor, "--json"])
            self.assertEqual(poses.returncode, 0, poses.stderr)
            self.assertEqual(len(json.loads(poses.stdout)["poses"]), count, sensor)

    def test_skip_bad_uploads_the_rest_and_lists_what_it_left_out(self):
        directory = os.path.join(self.tmp.name, "skip")
        write_run(directory, [box(2000, 5.0, 6), None, box(2000, 5.0, 7), None,
                              box(2000, 5.0, 8)])
        name = self.new_map()
        result = self.upload(name, directory, "--skip-bad")
        self.assertEqual(result.returncode, 0, result.stdout + result.stderr)
        self.assertIn("done: 3/5 scans stored in map %s, session r1.skip" % name, result.stdout)
        self.assertIn("  left out 2 bad scans (--skip-bad), never sent:\n    scan seq 2: ",
                      result.stdout)
        self.assertIn("    scan seq 4: ", result.stdout)
        self.assertEqual(self.map_info(name)["scans"], 3)
        # Again: nothing new is stored, the same two are left out.
        result = self.upload(name, directory, "--skip-bad")
        self.assertEqual(result.returncode, 0, result.stdout + result.stderr)
        self.assertIn("left out 2 bad scans", result.stdout)
        self.assertEqual(self.map_info(name)["scans"], 3)


def main():
    global ARGS
    ARGS, run_tests = daemon_fixture.parse_args_and_run_tests()
    run_tests()


if __name__ == "__main__":
    main()
