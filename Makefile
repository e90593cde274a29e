# pbgi pipeline. `make render` bakes and renders the default scene; `make test` runs the
# tests. Every stage output depends on its inputs and on the binary that writes it, so
# make reruns exactly the stages an edit invalidates.

SCENE ?= cornell-box
SCENE_DIR ?= scenes/$(SCENE)
# The scene description; a variant in the same folder shares its shots.toml.
SCENE_FILE ?= $(SCENE_DIR)/scene.toml
OUT ?= out/$(SCENE)
BIN ?= target/release
CARGO ?= cargo

STAGES := surfelize bake-direct build-tree gather pbgi-dump pbgi-reference pbgi-compare pbgi-report pbgi-export
STAGE_BINS := $(addprefix $(BIN)/,$(STAGES))
# pbgi-report embeds scripts/mitsuba_render.py.
RUST_SOURCES := $(shell find src formats/src stages/src -name '*.rs') scripts/mitsuba_render.py \
	Cargo.toml formats/Cargo.toml stages/Cargo.toml $(wildcard Cargo.lock)

.DELETE_ON_ERROR:
.PHONY: all render bake build test lint bench clean reference audit

all: render

build: $(STAGE_BINS)

# One cargo invocation builds every stage; the touch gives make a fresh timestamp even
# when cargo found nothing to relink.
$(STAGE_BINS) &: $(RUST_SOURCES)
	$(CARGO) build --release --locked -p pbgi-stages $(addprefix --bin ,$(STAGES))
	@touch $(STAGE_BINS)

# surfelize writes a depfile naming scene.toml and every OBJ/MTL it read.
-include $(OUT)/scene.d

$(OUT)/scene.pbgi $(OUT)/surfels.pbgi &: $(SCENE_FILE) $(BIN)/surfelize
	$(BIN)/surfelize $(SCENE_FILE) --out $(OUT) --depfile $(OUT)/scene.d

$(OUT)/direct.pbgi: $(OUT)/scene.pbgi $(OUT)/surfels.pbgi $(BIN)/bake-direct
	$(BIN)/bake-direct $(OUT)

$(OUT)/tree.pbgi: $(OUT)/scene.pbgi $(OUT)/surfels.pbgi $(OUT)/direct.pbgi $(BIN)/build-tree
	$(BIN)/build-tree $(OUT)

bake: $(OUT)/tree.pbgi

# Shots: every [[shot]] name in shots.toml, or the one named by SHOT=. Each shot's
# render depends on shots.toml and the bake, never the other way round, so editing a
# camera reruns gather alone.
SHOTS_FILE := $(SCENE_DIR)/shots.toml
ALL_SHOTS := $(shell sed -n 's/^[[:space:]]*name[[:space:]]*=[[:space:]]*"\([^"]*\)".*/\1/p' $(SHOTS_FILE) 2>/dev/null)
SHOT ?= $(ALL_SHOTS)
RENDERS := $(foreach s,$(SHOT),$(OUT)/$(s).exr)

# A shot whose reference `make reference` has rendered since the scene and its cameras
# last changed (newer than shots.toml and every file surfelize read, by the depfile) is
# compared with it when gather next renders the shot; gather itself checks that the
# reference fits (size, path length, spp) and only warns when it does not. A reference
# older than an edit is never passed (make's own rule would also redo it after a change
# to surfelize or pbgi-reference; this check looks at the sources alone).
SCENE_INPUTS = $(SCENE_FILE) $(shell sed -n '/^  /{s/^  //;s/ \\$$//;p;}' $(OUT)/scene.d 2>/dev/null)
fresh_reference = $(and $(wildcard $(OUT)/scene.d),$(wildcard $(OUT)/$(1).ref.exr),$(if $(shell find -H $(SHOTS_FILE) $(SCENE_INPUTS) -newer $(OUT)/$(1).ref.exr 2>/dev/null),,$(OUT)/$(1).ref.exr))

$(OUT)/%.exr: $(SHOTS_FILE) $(OUT)/scene.pbgi $(OUT)/tree.pbgi $(BIN)/gather
	$(BIN)/gather $(OUT) --shots $(SHOTS_FILE) --shot $*$(foreach r,$(call fresh_reference,$*), --reference-if-fits $(r))

render: $(RENDERS)

# Gathering checked against ray casting at AUDIT_N×AUDIT_N pixel centres of each shot
# (gather --audit): a summary line per shot and OUT/SHOT.audit.json. Always reruns (it
# is a measurement); the bake it reads is made first if it is out of date. One gather
# for all the shots (SHOT=, else every shot: gather's own default when none is named).
AUDIT_N ?= 12
audit: $(SHOTS_FILE) $(OUT)/scene.pbgi $(OUT)/tree.pbgi $(BIN)/gather
	$(BIN)/gather $(OUT) --shots $(SHOTS_FILE)$(foreach s,$(SHOT), --shot $(s)) --audit $(AUDIT_N)

# A converged path-traced reference per shot (the error figures' ground truth):
# REF_SPP samples per pixel, path length 3 (direct light plus one indirect bounce, what
# gather computes).
REF_SPP ?= 1024
REF_DEPTH ?= 3
$(OUT)/%.ref.exr: $(SHOTS_FILE) $(OUT)/scene.pbgi $(BIN)/pbgi-reference
	$(BIN)/pbgi-reference $(OUT) --shots $(SHOTS_FILE) --shot $* --spp $(REF_SPP) --max-depth $(REF_DEPTH)

reference: $(foreach s,$(SHOT),$(OUT)/$(s).ref.exr)

# Error against run time (pbgi-report): gather's max-solid-angle x resolution sweep and
# the path tracer's spp sweep on one shot (SHOT=, else the first), against the shot's
# reference rendered at REPORT_REF_SPP (the reference rule above, raised for the report;
# pbgi-report renders its own in $(OUT)/report when an older one has fewer samples).
# Mitsuba 3 is timed too when REPORT_MITSUBA names a Python with it: PBGI_MITSUBA_PYTHON,
# else .venv-mitsuba/bin/python where it exists (REPORT_MITSUBA= leaves Mitsuba out).
# REPORT_FLAGS passes more, e.g. REPORT_FLAGS=--quick or
# REPORT_FLAGS="--variant 'pbgi:' --variant 'factorized:--factorized'".
REPORT_REF_SPP ?= 4096
REPORT_SHOT = $(firstword $(SHOT))
REPORT_MITSUBA ?= $(or $(PBGI_MITSUBA_PYTHON),$(wildcard .venv-mitsuba/bin/python))
REPORT_FLAGS ?=
.PHONY: report
report: REF_SPP = $(REPORT_REF_SPP)
report: $(OUT)/tree.pbgi $(OUT)/$(REPORT_SHOT).ref.exr $(BIN)/pbgi-report $(BIN)/gather $(BIN)/pbgi-reference \
		$(BIN)/pbgi-export
	$(BIN)/pbgi-report $(OUT) --shots $(SHOTS_FILE) --shot $(REPORT_SHOT) --reference $(OUT)/$(REPORT_SHOT).ref.exr \
		--ref-spp $(REPORT_REF_SPP) --max-depth $(REF_DEPTH) -o $(OUT)/report \
		$(if $(REPORT_MITSUBA),--mitsuba $(REPORT_MITSUBA) --scene $(SCENE_FILE)) $(REPORT_FLAGS)

test:
	$(CARGO) test --workspace --locked

lint:
	$(CARGO) fmt --all --check
	$(CARGO) clippy --workspace --all-targets --locked -- -D warnings

bench:
	$(CARGO) bench --locked -p pbgi-stages --bench pipeline

# Fuzzing (fuzz/, a crate of its own): each target in turn for FUZZ_SECONDS, on stable
# Rust (`-s none`: coverage-guided, no sanitizer), from a seed corpus of a tiny bake
# (fuzz/seed/scene.toml) and the project's scene files. Needs cargo-fuzz
# (`cargo install cargo-fuzz --locked`), which this target never installs. Findings land
# in fuzz/artifacts/TARGET/; replay one with `cargo fuzz run TARGET -s none FILE`.
FUZZ_SECONDS ?= 60
FUZZ_TARGETS ?= scene_archive surfels_archive direct_archive tree_archive scene_toml shots_toml
FUZZ_BAKE := fuzz/corpus/seed-bake
.PHONY: fuzz fuzz-tool
fuzz-tool:
	@$(CARGO) fuzz --version >/dev/null 2>&1 || { echo "make fuzz: cargo-fuzz is not installed; install it with: cargo install cargo-fuzz --locked" >&2; exit 1; }

fuzz: fuzz-tool $(BIN)/surfelize $(BIN)/bake-direct $(BIN)/build-tree
	$(BIN)/surfelize fuzz/seed/scene.toml -o $(FUZZ_BAKE) -q
	$(BIN)/bake-direct $(FUZZ_BAKE) -q
	$(BIN)/build-tree $(FUZZ_BAKE) -q
	for k in scene surfels direct tree; do \
		mkdir -p fuzz/corpus/$${k}_archive && cp $(FUZZ_BAKE)/$$k.pbgi fuzz/corpus/$${k}_archive/seed-$$k.pbgi || exit 1; \
	done
	mkdir -p fuzz/corpus/scene_toml fuzz/corpus/shots_toml
	cp fuzz/seed/scene.toml fuzz/corpus/scene_toml/seed-fuzz.toml
	for s in scenes/*/; do n=$$(basename $$s); \
		for f in $$s*.toml; do case $$f in */shots.toml) d=shots_toml;; *) d=scene_toml;; esac; \
			cp $$f fuzz/corpus/$$d/seed-$$n-$$(basename $$f) || exit 1; done; \
	done
	for t in $(FUZZ_TARGETS); do \
		$(CARGO) fuzz run $$t -s none -- -max_total_time=$(FUZZ_SECONDS) || exit 1; \
	done

clean:
	rm -rf out
	$(CARGO) clean
