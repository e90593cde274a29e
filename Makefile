# pbgi pipeline. `make render` bakes and renders the default scene; `make test` runs the
# tests. Every stage output depends on its inputs and on the binary that writes it, so
# make reruns exactly the stages an edit invalidates.

SCENE ?= cornell-box
SCENE_DIR := scenes/$(SCENE)
OUT := out/$(SCENE)
BIN := target/release
CARGO ?= cargo

STAGES := surfelize bake-direct build-tree pbgi-dump
STAGE_BINS := $(addprefix $(BIN)/,$(STAGES))
RUST_SOURCES := $(shell find src formats/src stages/src -name '*.rs') \
	Cargo.toml formats/Cargo.toml stages/Cargo.toml $(wildcard Cargo.lock)

.DELETE_ON_ERROR:
.PHONY: all render build test lint bench clean

all: render

build: $(STAGE_BINS)

# One cargo invocation builds every stage; the touch gives make a fresh timestamp even
# when cargo found nothing to relink.
$(STAGE_BINS) &: $(RUST_SOURCES)
	$(CARGO) build --release --locked -p pbgi-stages $(addprefix --bin ,$(STAGES))
	@touch $(STAGE_BINS)

# surfelize writes a depfile naming scene.toml and every OBJ/MTL it read.
-include $(OUT)/scene.d

$(OUT)/scene.pbgi $(OUT)/surfels.pbgi &: $(SCENE_DIR)/scene.toml $(BIN)/surfelize
	$(BIN)/surfelize $(SCENE_DIR)/scene.toml --out $(OUT) --depfile $(OUT)/scene.d

$(OUT)/direct.pbgi: $(OUT)/scene.pbgi $(OUT)/surfels.pbgi $(BIN)/bake-direct
	$(BIN)/bake-direct $(OUT)

$(OUT)/tree.pbgi: $(OUT)/surfels.pbgi $(OUT)/direct.pbgi $(BIN)/build-tree
	$(BIN)/build-tree $(OUT)

render: $(OUT)/tree.pbgi $(BIN)/pbgi-dump
	@$(BIN)/pbgi-dump $(OUT)/scene.pbgi $(OUT)/surfels.pbgi $(OUT)/direct.pbgi $(OUT)/tree.pbgi

test:
	$(CARGO) test --workspace --locked

lint:
	$(CARGO) fmt --all --check
	$(CARGO) clippy --workspace --all-targets --locked -- -D warnings

bench:
	$(CARGO) bench --locked -p pbgi-stages --bench pipeline

clean:
	rm -rf out
	$(CARGO) clean
