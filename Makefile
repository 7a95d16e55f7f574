# The two commands of the README, and the few others a developer wants.
#   make demo   set-up if needed, build, run a simulated robot into a fresh hybridmapd, print the map
#   make test   set-up if needed, build, run the whole test suite (ctest)
#   make package  a .deb of the programs, models, scenes, viewer and a systemd unit (CPack)
#   make fuzz   the fuzz targets, FUZZ_SECONDS (600) each; make check-asan / check-tsan: the tests
#               under ASan+UBSan / TSan (docs/reliability.md)
#   make bench  the benchmarks, each beside its baseline: bench/results/*.json, docs/BENCHMARKS.md
#               and its plots (~20 min); make bench-quick: the same report on smaller work (< 3 min)
BUILD_DIR ?= build
JOBS ?= 2
CMAKE_FLAGS ?=
# HYBRIDMAP_WERROR=ON (CI sets it): warnings are errors.
HYBRIDMAP_WERROR ?= OFF
# ccache: relative paths, so clones in other folders share the cache.
export CCACHE_BASEDIR ?= $(CURDIR)
export CCACHE_NOHASHDIR ?= 1

.PHONY: all setup configure build test demo bench bench-quick package clean fuzz check-asan check-tsan

all: build

setup:
	@bash scripts/setup

configure: setup
	@cmake -S . -B $(BUILD_DIR) -G Ninja -DCMAKE_BUILD_TYPE=Release -DHYBRIDMAP_WERROR=$(HYBRIDMAP_WERROR) $(CMAKE_FLAGS) >/dev/null

build: configure
	@cmake --build $(BUILD_DIR) -j$(JOBS)

test: build
	@ctest --test-dir $(BUILD_DIR) --output-on-failure -j$(JOBS)

demo: build
	@bash scripts/demo $(BUILD_DIR)

bench: build
	@bash scripts/bench $(BUILD_DIR)

bench-quick: build
	@bash scripts/bench $(BUILD_DIR) --quick

# A Debian package (CPack): hybridmapd, hybridmap, the model library, the scenes, the viewer and a
# systemd unit, into $(BUILD_DIR)/hybridmap_*.deb.
package: build
	@cd $(BUILD_DIR) && cpack -G DEB

clean:
	@rm -rf $(BUILD_DIR)

# The fuzz targets of fuzz/ (clang, ASan + UBSan, build-fuzz/), each for FUZZ_SECONDS over its
# corpus (docs/reliability.md, "Hostile input: the fuzz targets"); `make fuzz FUZZ_TARGETS=fuzz_scene FUZZ_SECONDS=60`.
FUZZ_SECONDS ?= 600
FUZZ_TARGETS ?=
fuzz: setup
	@bash scripts/fuzz --build-dir build-fuzz --seconds $(FUZZ_SECONDS) $(FUZZ_TARGETS)

# The unit and end-to-end tests built with sanitizers (gcc), each in a build directory of its own:
# ASan + UBSan (build-asan/), TSan (build-tsan/). A cold build of either takes longer than the
# normal one; CI does not run them (docs/reliability.md). CHECK_TESTS: a ctest -R regex;
# CHECK_TARGETS: build only these targets (e.g. `CHECK_TARGETS=io_test CHECK_TESTS=ScanIo`).
CHECK_TESTS ?= .
CHECK_TARGETS ?=
SANITIZER_CMAKE = -S . -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DHYBRIDMAP_BUILD_BENCH=OFF
ASAN_FLAGS = -fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer
TSAN_FLAGS = -fsanitize=thread -fno-omit-frame-pointer
# An allocation over 1 GiB fails at once: the isolated decoders' children have no address-space
# limit under ASan (core/isolated_call.h), and Draco asks for 13.5 GB on a crafted payload.
CHECK_ASAN_OPTIONS = detect_leaks=1:allocator_may_return_null=1:max_allocation_size_mb=1024
# $(call sanitizer_check,build dir,compile and link flags,environment of ctest)
define sanitizer_check
	@cmake $(SANITIZER_CMAKE) -B $(1) "-DCMAKE_CXX_FLAGS=$(2)" "-DCMAKE_EXE_LINKER_FLAGS=$(2)" >/dev/null
	@cmake --build $(1) -j$(JOBS) $(if $(CHECK_TARGETS),--target $(CHECK_TARGETS))
	@$(3) ctest --test-dir $(1) --output-on-failure -j$(JOBS) -R '$(CHECK_TESTS)' -LE fuzz
endef

check-asan: setup
	$(call sanitizer_check,build-asan,$(ASAN_FLAGS),ASAN_OPTIONS=$(CHECK_ASAN_OPTIONS))

check-tsan: setup
	$(call sanitizer_check,build-tsan,$(TSAN_FLAGS),TSAN_OPTIONS=halt_on_error=1)
