"""Shared by the Python end-to-end tests: their command line and a hybridmapd of their own.

Each test script runs as `python3 SCRIPT --cli-bin CLI --server-bin HYBRIDMAPD [unittest args]`
(tests/CMakeLists.txt); Python puts the script's directory on sys.path, so they import this.
"""
import argparse
import os
import subprocess
import sys
import time
import unittest


def parse_args_and_run_tests():
    """Parses --cli-bin and --server-bin, hands the rest to unittest; returns the two paths."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--cli-bin", required=True)
    parser.add_argument("--server-bin", required=True)
    args, rest = parser.parse_known_args()
    return args, lambda: unittest.main(argv=[sys.argv[0]] + rest, verbosity=2)


def start_daemon(server_bin, directory, env):
    """A hybridmapd on 127.0.0.1 (a free port) over DIRECTORY/m.sqlite, without hybrid pass or
    models; returns (process, address) once its port file names the port (at most 20 s)."""
    port_file = os.path.join(directory, "port")
    server = subprocess.Popen(
        [server_bin, "--listen", "127.0.0.1:0", "--db", os.path.join(directory, "m.sqlite"),
         "--port-file", port_file, "--log-level", "error", "--hybrid-pass", "off",
         "--models", "none"], env=env)
    port = ""
    for _ in range(400):
        if os.path.exists(port_file):
            with open(port_file) as f:
                port = f.read().strip()
            if port:
                break
        time.sleep(0.05)
    if not port:
        server.kill()
        raise RuntimeError("hybridmapd did not write its port file within 20 s")
    return server, "127.0.0.1:" + port
