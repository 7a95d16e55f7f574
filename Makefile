# The two commands of the README, and the few others a developer wants.
#   make demo   set-up if needed, build, run a simulated robot into a fresh hybridmapd, print the map
#   make test   set-up if needed, build, run the whole test suite (ctest)
#   make package  a .deb of the programs, models, scenes, viewer and a systemd unit (CPack)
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

.PHONY: all setup configure build test demo bench bench-quick package clean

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
