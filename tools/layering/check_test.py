#!/usr/bin/python3
"""Tests of tools/layering/check.py: it passes a clean tree and fails each kind of violation,
with the project's real rules and with small rules of its own. Run by ctest (layering_check_test).
"""

import os
import subprocess
import sys
import tempfile
import textwrap
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
CHECK = os.path.join(HERE, "check.py")
REAL_RULES = os.path.join(HERE, "rules.txt")

SMALL_RULES = """
core:
core forbid: pcl/
lib: core
lib forbid-link: PkgConfig::SQLITE3
app: lib core
"""


class LayeringCheckTest(unittest.TestCase):
    def make_tree(self, files):
        root = tempfile.mkdtemp(prefix="layering_test_")
        for rel, text in files.items():
            path = os.path.join(root, rel)
            os.makedirs(os.path.dirname(path), exist_ok=True)
            with open(path, "w", encoding="utf-8") as f:
                f.write(textwrap.dedent(text))
        return root

    def run_check(self, root, rules_text=None, rules_path=None):
        if rules_text is not None:
            rules_path = os.path.join(root, "rules.txt")
            with open(rules_path, "w", encoding="utf-8") as f:
                f.write(rules_text)
        result = subprocess.run([sys.executable, CHECK, "--root", root, "--rules", rules_path],
                                capture_output=True, text=True, check=False)
        return result.returncode, result.stdout + result.stderr

    def clean_files(self):
        return {
            "core/pose.h": '#include <cstdint>\n',
            "lib/a.h": '#include "core/pose.h"\n',
            "lib/a.cc": '#include "lib/a.h"\n#include "core/pose.h"\n',
            "app/main.cc": '#include "lib/a.h"\n',
            "lib/CMakeLists.txt": "add_library(hm_lib STATIC a.cc)\n"
                                  "target_link_libraries(hm_lib PUBLIC hm_core)\n",
            "core/CMakeLists.txt": "add_library(hm_core STATIC pose.cc)\n",
            "app/CMakeLists.txt": "add_executable(hm_app main.cc)\n"
                                  "target_link_libraries(hm_app PRIVATE hm_lib)\n",
        }

    def test_clean_tree_passes(self):
        code, out = self.run_check(self.make_tree(self.clean_files()), SMALL_RULES)
        self.assertEqual(code, 0, out)
        self.assertIn("layering: ok", out)

    def test_include_against_the_rules_fails_and_names_file_line_and_rule(self):
        files = self.clean_files()
        files["lib/b.cc"] = '#include "core/pose.h"\n#include "app/main.h"\n'
        code, out = self.run_check(self.make_tree(files), SMALL_RULES)
        self.assertEqual(code, 1, out)
        self.assertIn('lib/b.cc:2: includes "app/main.h" (app): lib may use only core', out)

    def test_forbidden_third_party_header_fails(self):
        files = self.clean_files()
        files["core/cloud.cc"] = "#include <pcl/point_types.h>\n"
        code, out = self.run_check(self.make_tree(files), SMALL_RULES)
        self.assertEqual(code, 1, out)
        self.assertIn("core/cloud.cc:1: includes <pcl/point_types.h>: core never includes pcl/", out)

    def test_link_against_the_rules_fails(self):
        files = self.clean_files()
        files["core/CMakeLists.txt"] = ("add_library(hm_core STATIC pose.cc)\n"
                                        "target_link_libraries(hm_core PRIVATE hm_lib)\n")
        code, out = self.run_check(self.make_tree(files), SMALL_RULES)
        self.assertEqual(code, 1, out)
        self.assertIn("core/CMakeLists.txt: hm_core links hm_lib (lib): core may use only itself", out)

    def test_forbidden_link_fails(self):
        files = self.clean_files()
        files["lib/CMakeLists.txt"] = ("add_library(hm_lib STATIC a.cc)\n"
                                       "target_link_libraries(hm_lib PRIVATE PkgConfig::SQLITE3)\n")
        code, out = self.run_check(self.make_tree(files), SMALL_RULES)
        self.assertEqual(code, 1, out)
        self.assertIn("hm_lib links PkgConfig::SQLITE3: lib never links it", out)

    def test_a_cycle_in_the_rules_is_refused(self):
        code, out = self.run_check(self.make_tree(self.clean_files()),
                                   SMALL_RULES + "core: app\n")
        self.assertEqual(code, 2, out)
        self.assertIn("cycle", out)
        self.assertIn("core -> app", out)

    def test_a_file_outside_every_folder_is_reported(self):
        files = self.clean_files()
        files["stray/x.cc"] = "int x;\n"
        code, out = self.run_check(self.make_tree(files), SMALL_RULES)
        self.assertEqual(code, 1, out)
        self.assertIn("stray/x.cc: in no folder of the rules", out)

    def test_build_trees_are_not_checked(self):
        files = self.clean_files()
        files["my-build/CMakeCache.txt"] = "# a build tree\n"
        files["my-build/gen/x.pb.cc"] = '#include "app/main.h"\n'
        code, out = self.run_check(self.make_tree(files), SMALL_RULES)
        self.assertEqual(code, 0, out)

    # The project's own rules catch the mistakes the layout issue found on the old tree.
    def test_real_rules_refuse_the_old_trees_mistakes(self):
        root = self.make_tree({
            "client/client.cc": '#include "core/content_hash.h"\n#include "storage/map_store.h"\n',
            "mapping/registration/x.cc": "#include <grpcpp/grpcpp.h>\n",
            "mapping/hybrid/y.cc": '#include "sim/scene.h"\n',
            "storage/z.cc": "#include <pcl/point_cloud.h>\n",
            "engine/w.cc": '#include "service/status.h"\n',
        })
        code, out = self.run_check(root, rules_path=REAL_RULES)
        self.assertEqual(code, 1, out)
        self.assertIn('client/client.cc:2: includes "storage/map_store.h" (storage)', out)
        self.assertNotIn("client/client.cc:1", out)
        self.assertIn("mapping/registration/x.cc:1: includes <grpcpp/grpcpp.h>", out)
        self.assertIn('mapping/hybrid/y.cc:1: includes "sim/scene.h" (sim)', out)
        self.assertIn("storage/z.cc:1: includes <pcl/point_cloud.h>: storage never includes pcl/", out)
        self.assertIn('engine/w.cc:1: includes "service/status.h" (service)', out)


if __name__ == "__main__":
    unittest.main()
