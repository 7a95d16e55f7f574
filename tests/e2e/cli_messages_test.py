#!/usr/bin/env python3
"""Every failure of `hybridmap` says what failed and why (issue 20): each command below fails, and
the test asserts its exit status and the words of its message on stderr. Also: `simulate` finds
its scene from any working directory when run from the build tree, and a copy of the program
outside the build tree with no installed data names the places it looked.

Usage: cli_messages_test.py --cli-bin build/cli/hybridmap --server-bin build/server/hybridmapd
"""
import os
import shutil
import subprocess
import tempfile
import unittest

import daemon_fixture

ARGS = None


def run(argv, cwd=None, env=None, timeout=60):
    return subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)


class CliMessagesTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.TemporaryDirectory()
        cls.env = {k: v for k, v in os.environ.items() if not k.startswith("HYBRIDMAP_")}
        cls.server, cls.address = daemon_fixture.start_daemon(ARGS.server_bin, cls.tmp.name,
                                                              cls.env)
        assert run([ARGS.cli_bin, "map", "create", "--server", cls.address, "empty"]).returncode == 0

    @classmethod
    def tearDownClass(cls):
        cls.server.terminate()
        cls.server.wait(timeout=30)
        cls.tmp.cleanup()

    def expect_failure(self, args, code, *words, cwd=None):
        result = run([ARGS.cli_bin] + args, cwd=cwd or self.tmp.name, env=self.env)
        self.assertEqual(result.returncode, code, (args, result.stdout, result.stderr))
        for word in words:
            self.assertIn(word, result.stderr, (args, result.stderr))
        return result.stderr

    def test_simulate_with_a_missing_scene_says_which_file(self):
        self.expect_failure(["simulate", "--scene", "missing.json", "--out", "x"], 1,
                            "error:", "cannot open scene file missing.json")

    def test_simulate_outside_the_source_tree_finds_its_scene(self):
        out = os.path.join(self.tmp.name, "run")
        result = run([ARGS.cli_bin, "simulate", "--stops", "1", "--out", out], cwd="/",
                     env=self.env)
        self.assertEqual(result.returncode, 0, result.stderr)
        self.assertTrue(os.path.exists(os.path.join(out, "poses.txt")))

    def test_a_program_with_no_data_names_where_it_looked(self):
        lonely = os.path.join(self.tmp.name, "bin", "hybridmap")
        os.makedirs(os.path.dirname(lonely))
        shutil.copy(ARGS.cli_bin, lonely)
        result = run([lonely, "simulate", "--stops", "1", "--out", "x"], cwd=self.tmp.name,
                     env=self.env)
        if result.returncode == 0:
            self.skipTest("an installed data dir exists on this machine")
        self.assertEqual(result.returncode, 1)
        self.assertIn("no scenes directory found", result.stderr)
        self.assertIn("share/hybridmap/sim/scenes", result.stderr)
        self.assertIn("HYBRIDMAP_DATA_DIR", result.stderr)

    def test_server_errors_name_the_map_and_the_code(self):
        self.expect_failure(["map", "info", "--server", self.address, "nomap"], 1, "error:",
                            "nomap", "NOT_FOUND")
        self.expect_failure(["grid", "--server", self.address, "empty", "--out", "g"], 1, "error:",
                            "has no points")
        self.expect_failure(["render", "--server", self.address, "empty", "--out", "r.png"], 1,
                            "error:", "empty")

    def test_an_unreachable_server_is_named(self):
        self.expect_failure(["map", "list", "--server", "127.0.0.1:1"], 1, "error:",
                            "UNAVAILABLE")

    def test_bad_local_input_is_named(self):
        self.expect_failure(["upload", "--server", self.address, "--map", "empty", "--robot", "r",
                             "nodir"], 2, "error:", "nodir")
        self.expect_failure(["tiles", "--server", self.address, "empty", "--bbox", "1,2"], 2,
                            "error:", "--bbox")
        self.expect_failure(["map", "info", "--server", self.address, "bad name!"], 2, "error:",
                            "map id")
        self.expect_failure(["eval", "ate", "nofile.txt", "nofile2.txt"], 2, "error:", "no such file")
        self.expect_failure(["library", "signatures", "--models", "/nonexistent"], 1, "error:",
                            "/nonexistent")

    def test_usage_errors_say_what_is_wrong(self):
        self.expect_failure(["nosuchcommand"], 2, "nosuchcommand", "--help")
        self.expect_failure(["map", "info", "--server", self.address, "empty", "--no-such-flag"], 2,
                            "--no-such-flag")
        self.expect_failure(["grid", "--server", self.address, "empty"], 2, "--out")
        self.expect_failure(["render", "--server", self.address, "empty", "--out", "r.png",
                             "--layer", "nolayer"], 2, "nolayer")

    def test_an_unwritable_output_is_named(self):
        out = os.path.join(self.tmp.name, "run")
        run([ARGS.cli_bin, "simulate", "--stops", "1", "--out", out], env=self.env)
        self.expect_failure(["simulate", "--stops", "1", "--out", "/proc/nope/run"], 1, "error:",
                            "/proc/nope/run")


def main():
    global ARGS
    ARGS, run_tests = daemon_fixture.parse_args_and_run_tests()
    run_tests()


if __name__ == "__main__":
    main()
