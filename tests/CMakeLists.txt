# End-to-end and contract tests: real hybridmapd processes on 127.0.0.1, real SQLite files (and a
# private PostgreSQL server for postgres_e2e_test).
add_library(hybridmap_testing STATIC testing/server_process.cc testing/test_store.cc)
target_include_directories(hybridmap_testing PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(hybridmap_testing PUBLIC GTest::gtest hybridmap_storage
  PRIVATE hybridmap_storage_sqlite hybridmap_storage_postgres hybridmap_postgres_testing)
hybridmap_set_warnings(hybridmap_testing)

hybridmap_add_test(NAME ingest_e2e_test
  SOURCES e2e/ingest_e2e_test.cc
  LIBS hybridmap_testing hybridmap_client hybridmap_io PkgConfig::SQLITE3
  LABELS e2e TIMEOUT 300)
target_compile_definitions(ingest_e2e_test PRIVATE
  HYBRIDMAPD_PATH="$<TARGET_FILE:hybridmapd>"
  HYBRIDMAP_CLI_PATH="$<TARGET_FILE:hybridmap>")
add_dependencies(ingest_e2e_test hybridmapd hybridmap)

# What an upload session is: its recording's fingerprint, the seq window, the token that opened it.
hybridmap_add_test(NAME session_identity_e2e_test
  SOURCES e2e/session_identity_e2e_test.cc
  LIBS hybridmap_testing hybridmap_client hybridmap_io PkgConfig::SQLITE3
  LABELS e2e TIMEOUT 300)
target_compile_definitions(session_identity_e2e_test PRIVATE
  HYBRIDMAPD_PATH="$<TARGET_FILE:hybridmapd>"
  HYBRIDMAP_CLI_PATH="$<TARGET_FILE:hybridmap>")
add_dependencies(session_identity_e2e_test hybridmapd hybridmap)

# hybridmapd --store postgres://... on a PostgreSQL server the test starts: answers as on SQLite.
hybridmap_add_test(NAME postgres_e2e_test
  SOURCES e2e/postgres_e2e_test.cc
  LIBS hybridmap_testing hybridmap_postgres_testing nlohmann_json::nlohmann_json
  LABELS e2e TIMEOUT 300)
target_compile_definitions(postgres_e2e_test PRIVATE
  HYBRIDMAPD_PATH="$<TARGET_FILE:hybridmapd>"
  HYBRIDMAP_CLI_PATH="$<TARGET_FILE:hybridmap>"
  HYBRIDMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(postgres_e2e_test hybridmapd hybridmap)

# Contract test from a second language: Debian's /usr/bin/python3 with python3-grpcio.
add_test(NAME contract_python
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/contract/ingest_contract_test.py
          --server-bin $<TARGET_FILE:hybridmapd> --proto-dir ${PROJECT_SOURCE_DIR}/proto)
set_tests_properties(contract_python PROPERTIES TIMEOUT 300 LABELS contract)
add_test(NAME contract_query_python
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/contract/query_contract_test.py
          --server-bin $<TARGET_FILE:hybridmapd> --proto-dir ${PROJECT_SOURCE_DIR}/proto
          --cli-bin $<TARGET_FILE:hybridmap>)
set_tests_properties(contract_query_python PROPERTIES TIMEOUT 300 LABELS contract)

# The README's demo, shortened (2 stops): keeps `make demo` working.
add_test(NAME demo_smoke
  COMMAND bash ${PROJECT_SOURCE_DIR}/scripts/demo ${CMAKE_BINARY_DIR}
  WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
set_tests_properties(demo_smoke PROPERTIES TIMEOUT 300 LABELS e2e
  ENVIRONMENT "HYBRIDMAP_DEMO_DIR=${CMAKE_BINARY_DIR}/demo_smoke;HYBRIDMAP_DEMO_STOPS=2"
  PASS_REGULAR_EXPRESSION "integrity: ok")

hybridmap_add_test(NAME mapping_e2e_test
  SOURCES e2e/mapping_e2e_test.cc
  LIBS hybridmap_testing hybridmap_io hybridmap_mapping_geometry
  LABELS e2e TIMEOUT 600)
target_compile_definitions(mapping_e2e_test PRIVATE
  HYBRIDMAPD_PATH="$<TARGET_FILE:hybridmapd>"
  HYBRIDMAP_CLI_PATH="$<TARGET_FILE:hybridmap>"
  HYBRIDMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(mapping_e2e_test hybridmapd hybridmap)

# Query.Localize through hybridmapd: scans of other routes at their true poses, and the codes.
hybridmap_add_test(NAME localize_e2e_test
  SOURCES e2e/localize_e2e_test.cc
  LIBS hybridmap_testing hybridmap_client hybridmap_io
  LABELS e2e TIMEOUT 180)
target_compile_definitions(localize_e2e_test PRIVATE
  HYBRIDMAPD_PATH="$<TARGET_FILE:hybridmapd>"
  HYBRIDMAP_CLI_PATH="$<TARGET_FILE:hybridmap>"
  HYBRIDMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(localize_e2e_test hybridmapd hybridmap)

# SR4000 + planar laser through hybridmapd (one session, and a restart halfway): ATE <= 3 cm.
hybridmap_add_test(NAME planar_laser_e2e_test
  SOURCES e2e/planar_laser_e2e_test.cc
  LIBS hybridmap_testing hybridmap_io hybridmap_mapping_geometry nlohmann_json::nlohmann_json
  LABELS e2e TIMEOUT 300)
target_compile_definitions(planar_laser_e2e_test PRIVATE
  HYBRIDMAPD_PATH="$<TARGET_FILE:hybridmapd>"
  HYBRIDMAP_CLI_PATH="$<TARGET_FILE:hybridmap>"
  HYBRIDMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(planar_laser_e2e_test hybridmapd hybridmap)

# Four robots in one map through hybridmapd, one after another and all at once: ATE <= 2 cm each.
hybridmap_add_test(NAME fleet_e2e_test
  SOURCES e2e/fleet_e2e_test.cc
  LIBS hybridmap_testing hybridmap_io hybridmap_mapping_geometry nlohmann_json::nlohmann_json
  LABELS e2e TIMEOUT 600)
target_compile_definitions(fleet_e2e_test PRIVATE
  HYBRIDMAPD_PATH="$<TARGET_FILE:hybridmapd>"
  HYBRIDMAP_CLI_PATH="$<TARGET_FILE:hybridmap>"
  HYBRIDMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(fleet_e2e_test hybridmapd hybridmap)

# Start-up refusals: a second server on one database, a busy port, a port out of range.
hybridmap_add_test(NAME startup_e2e_test
  SOURCES e2e/startup_e2e_test.cc
  LIBS hybridmap_testing PkgConfig::SQLITE3
  LABELS e2e TIMEOUT 180)
target_compile_definitions(startup_e2e_test PRIVATE HYBRIDMAPD_PATH="$<TARGET_FILE:hybridmapd>"
  HYBRIDMAP_CLI_PATH="$<TARGET_FILE:hybridmap>")
add_dependencies(startup_e2e_test hybridmapd hybridmap)

hybridmap_add_test(NAME recovery_e2e_test
  SOURCES e2e/recovery_e2e_test.cc
  LIBS hybridmap_testing nlohmann_json::nlohmann_json
  LABELS e2e TIMEOUT 300)
target_compile_definitions(recovery_e2e_test PRIVATE
  HYBRIDMAPD_PATH="$<TARGET_FILE:hybridmapd>"
  HYBRIDMAP_CLI_PATH="$<TARGET_FILE:hybridmap>"
  HYBRIDMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(recovery_e2e_test hybridmapd hybridmap)

# The hybrid map through hybridmapd and the CLI (exports read back by the independent readers).
find_program(HYBRIDMAP_NODE_E2E node)
hybridmap_add_test(NAME hybrid_e2e_test
  SOURCES e2e/hybrid_e2e_test.cc
  LIBS hybridmap_testing hybridmap_client hybridmap_storage hybridmap_core
       nlohmann_json::nlohmann_json
  LABELS e2e TIMEOUT 300)
target_compile_definitions(hybrid_e2e_test PRIVATE
  HYBRIDMAPD_PATH="$<TARGET_FILE:hybridmapd>"
  HYBRIDMAP_CLI_PATH="$<TARGET_FILE:hybridmap>"
  HYBRIDMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
  HYBRIDMAP_EXPORT_CHECKER="${PROJECT_SOURCE_DIR}/export/testing/check_exports.py"
  HYBRIDMAP_GLTF_VALIDATOR="${PROJECT_SOURCE_DIR}/tools/validate_gltf.js"
  HYBRIDMAP_NODE="${HYBRIDMAP_NODE_E2E}")
add_dependencies(hybrid_e2e_test hybridmapd hybridmap)

# 8 readers while 3 robots ingest: every answer equals the map at the version it names.
hybridmap_add_test(NAME query_consistency_test
  SOURCES e2e/query_consistency_test.cc
  LIBS hybridmap_testing hybridmap_client
  LABELS e2e TIMEOUT 300)
target_compile_definitions(query_consistency_test PRIVATE HYBRIDMAPD_PATH="$<TARGET_FILE:hybridmapd>")
add_dependencies(query_consistency_test hybridmapd)

# Watch wake-up by the commit, GetDiff's objects, GetModel of a built-in model, answers above
# 4 MiB through the CLI.
hybridmap_add_test(NAME query_e2e_test
  SOURCES e2e/query_e2e_test.cc
  LIBS hybridmap_testing hybridmap_client hybridmap_storage hybridmap_core
       nlohmann_json::nlohmann_json
  LABELS e2e TIMEOUT 120)
target_compile_definitions(query_e2e_test PRIVATE
  HYBRIDMAPD_PATH="$<TARGET_FILE:hybridmapd>"
  HYBRIDMAP_CLI_PATH="$<TARGET_FILE:hybridmap>"
  HYBRIDMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(query_e2e_test hybridmapd hybridmap)

# The folder dependency rules (tools/layering/rules.txt) on the whole tree, and the checker's own
# tests (it fails on a deliberately wrong include, link, forbidden header and rule cycle).
add_test(NAME layering
  COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tools/layering/check.py --root ${PROJECT_SOURCE_DIR})
set_tests_properties(layering PROPERTIES TIMEOUT 60 LABELS lint)
add_test(NAME layering_check_test
  COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tools/layering/check_test.py)
set_tests_properties(layering_check_test PROPERTIES TIMEOUT 60 LABELS lint)
add_test(NAME clang_format
  COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tools/check_format.py --root ${PROJECT_SOURCE_DIR})
set_tests_properties(clang_format PROPERTIES TIMEOUT 120 LABELS lint)
add_test(NAME function_length
  COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tools/function_length.py --root ${PROJECT_SOURCE_DIR})
set_tests_properties(function_length PROPERTIES TIMEOUT 120 LABELS lint)
# The benchmark report's generator on a small fixture (no benchmark runs; scripts/bench runs them).
add_test(NAME bench_report_test
  COMMAND /usr/bin/python3 ${PROJECT_SOURCE_DIR}/tools/bench_report_test.py)
set_tests_properties(bench_report_test PROPERTIES TIMEOUT 120 LABELS tools)

# Every failure of the CLI says what failed and why; the scenes and models are found by default.
add_test(NAME cli_messages
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/e2e/cli_messages_test.py
          --cli-bin $<TARGET_FILE:hybridmap> --server-bin $<TARGET_FILE:hybridmapd>)
set_tests_properties(cli_messages PROPERTIES TIMEOUT 120 LABELS e2e)

# `hybridmap upload` does not trust its inputs: stray points, too few bits, a point at 1e30 m, a PCD
# of random bytes, --skip-bad (issue 22).
add_test(NAME upload_input
  COMMAND /usr/bin/python3 ${CMAKE_CURRENT_SOURCE_DIR}/e2e/upload_input_test.py
          --cli-bin $<TARGET_FILE:hybridmap> --server-bin $<TARGET_FILE:hybridmapd>)
set_tests_properties(upload_input PROPERTIES TIMEOUT 180 LABELS e2e)

# The web viewer in headless chromium (puppeteer-core from tools/node_modules): console errors,
# pixels, objects drawn as their models' meshes, a click's versions seen, the grid overlay, live
# updates within 2 s, the version slider. Screenshots are kept in
# build/web_test/. Skipped (exit 77) where chromium is absent.
find_program(HYBRIDMAP_NODE_WEB node)
if(HYBRIDMAP_NODE_WEB)
  add_test(NAME viewer_browser
    COMMAND ${HYBRIDMAP_NODE_WEB} ${CMAKE_CURRENT_SOURCE_DIR}/e2e/viewer_browser_test.mjs
            --cli $<TARGET_FILE:hybridmap> --server-bin $<TARGET_FILE:hybridmapd>
            --artefacts ${CMAKE_BINARY_DIR}/web_test)
  set_tests_properties(viewer_browser PROPERTIES TIMEOUT 300 LABELS "e2e;browser"
    SKIP_RETURN_CODE 77)
endif()

# `cmake --install` into a temporary prefix; the installed programs find the scenes, the model
# library (objects recognised without --models) and the viewer's files from outside both trees.
add_test(NAME install_prefix
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/install_test.sh ${CMAKE_BINARY_DIR})
set_tests_properties(install_prefix PROPERTIES TIMEOUT 180 LABELS e2e)

# The Debian package (CPack, as `make package` makes it) installed by `dpkg --root` into a
# temporary root whose dpkg database holds its dependencies as this machine has them (refused
# without them), the same checks from there, then `dpkg --purge` leaves no file. Root only.
add_test(NAME install_deb
  COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/install_test.sh --build-deb ${CMAKE_BINARY_DIR})
set_tests_properties(install_deb PROPERTIES TIMEOUT 300 LABELS e2e SKIP_RETURN_CODE 77)

# Who may do what (issue 19): the role matrix through a real hybridmapd with tokens.
hybridmap_add_test(NAME access_e2e_test
  SOURCES e2e/access_e2e_test.cc
  LIBS hybridmap_testing hybridmap_client
  LABELS e2e TIMEOUT 300)
target_compile_definitions(access_e2e_test PRIVATE HYBRIDMAPD_PATH="$<TARGET_FILE:hybridmapd>"
  HYBRIDMAP_CLI_PATH="$<TARGET_FILE:hybridmap>")
add_dependencies(access_e2e_test hybridmapd hybridmap)

# TLS, mutual TLS and the refusal to serve beyond loopback unprotected (issue 19); own CA via openssl.
hybridmap_add_test(NAME tls_e2e_test
  SOURCES e2e/tls_e2e_test.cc
  LIBS hybridmap_testing hybridmap_client
  LABELS e2e TIMEOUT 300)
target_compile_definitions(tls_e2e_test PRIVATE HYBRIDMAPD_PATH="$<TARGET_FILE:hybridmapd>")
add_dependencies(tls_e2e_test hybridmapd)

# Admin.Backup during an upload: integrity_check and the same tiles at the backup's version.
hybridmap_add_test(NAME backup_e2e_test
  SOURCES e2e/backup_e2e_test.cc
  LIBS hybridmap_testing hybridmap_client
  LABELS e2e TIMEOUT 300)
target_compile_definitions(backup_e2e_test PRIVATE HYBRIDMAPD_PATH="$<TARGET_FILE:hybridmapd>")
add_dependencies(backup_e2e_test hybridmapd)

# A fleet on one map: a RegionReplica follows another robot's uploads to exactly the latest tiles
# (commit → replica latency printed), resumes from its directory; `hybridmap watch --replica`.
hybridmap_add_test(NAME replica_e2e_test
  SOURCES e2e/replica_e2e_test.cc
  LIBS hybridmap_testing hybridmap_client
  LABELS e2e TIMEOUT 300)
target_compile_definitions(replica_e2e_test PRIVATE
  HYBRIDMAPD_PATH="$<TARGET_FILE:hybridmapd>"
  HYBRIDMAP_CLI_PATH="$<TARGET_FILE:hybridmap>"
  HYBRIDMAP_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(replica_e2e_test hybridmapd hybridmap)

# What stalled clients may pin in hybridmapd: partly received scans within their budget (issue 22).
hybridmap_add_test(NAME limits_e2e_test
  SOURCES e2e/limits_e2e_test.cc
  LIBS hybridmap_testing hybridmap_client
  LABELS e2e TIMEOUT 300)
target_compile_definitions(limits_e2e_test PRIVATE HYBRIDMAPD_PATH="$<TARGET_FILE:hybridmapd>")
add_dependencies(limits_e2e_test hybridmapd)
