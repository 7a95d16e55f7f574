# The project's one warnings function: every hybridmap target calls it.
function(hybridmap_set_warnings target)
  target_compile_options(${target} PRIVATE
    -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor -Wold-style-cast -Wcast-align
    -Woverloaded-virtual -Wnull-dereference -Wformat=2 -Wimplicit-fallthrough)
  if(HYBRIDMAP_WERROR)
    # GCC 12 reports these two from inside libstdc++'s streambuf and Eigen's SSE loads, inlined
    # into our code (false positives of its flow analysis): warnings, but not errors.
    target_compile_options(${target} PRIVATE -Werror -Wno-error=null-dereference
                                             -Wno-error=array-bounds)
  endif()
endfunction()

option(HYBRIDMAP_WERROR "Treat warnings as errors" OFF)

# hybridmap_add_test(NAME name SOURCES a.cc b.cc LIBS lib1 lib2 [LABELS l])
function(hybridmap_add_test)
  cmake_parse_arguments(T "" "NAME;TIMEOUT" "SOURCES;LIBS;LABELS" ${ARGN})
  add_executable(${T_NAME} ${T_SOURCES})
  target_link_libraries(${T_NAME} PRIVATE ${T_LIBS} GTest::gtest GTest::gmock GTest::gtest_main)
  hybridmap_set_warnings(${T_NAME})
  if(NOT T_TIMEOUT)
    set(T_TIMEOUT 300)
  endif()
  # (CMake drops empty list elements: add each property only with a value.)
  set(props TIMEOUT ${T_TIMEOUT})
  if(T_LABELS)
    list(APPEND props LABELS "${T_LABELS}")
  endif()
  if(HYBRIDMAP_REAL_DATA_DIR)
    list(APPEND props ENVIRONMENT "HYBRIDMAP_REAL_DATA=${HYBRIDMAP_REAL_DATA_DIR}")
  endif()
  gtest_discover_tests(${T_NAME} DISCOVERY_TIMEOUT 60 PROPERTIES ${props})
endfunction()
