# oneshot: every set-up step lives here. `make demo` and `make test` need nothing else
# than Rust and Python 3 on a fresh Debian/Ubuntu.

CARGO       ?= cargo
PYTHON      ?= python3
ORT_VERSION := 1.31.1
ORT_DIR     := $(CURDIR)/.ort
ORT_LIB     := $(ORT_DIR)/lib/libonnxruntime.so.$(ORT_VERSION)
DEMO_DIR    ?= out/demo
ONESHOT     := target/release/oneshot

# ort loads ONNX Runtime at run time from this path (the `load-dynamic` feature).
export ORT_DYLIB_PATH := $(ORT_LIB)

.PHONY: all build test demo bench ort lint

all: build

$(ORT_LIB):
	$(PYTHON) scripts/fetch_onnxruntime.py --version $(ORT_VERSION) --out $(ORT_DIR)

## ort: install ONNX Runtime from the pinned PyPI wheel into .ort/ (git-ignored)
ort: $(ORT_LIB)

build:
	$(CARGO) build --release --workspace

lint:
	$(CARGO) fmt --all --check
	$(CARGO) clippy --workspace --all-targets -- -D warnings

## test: every test (formatting and lints first)
test: ort lint
	$(CARGO) test --workspace

## demo: the main job on the embedded default
demo: ort build
	$(ONESHOT) sim --preset urban-loop --seed 1 --out $(DEMO_DIR)/urban-loop
	$(ONESHOT) sim --stats $(DEMO_DIR)/urban-loop
	$(ONESHOT) eval segmentation --dataset $(DEMO_DIR)/urban-loop/sequences/01 --sensor vlp16 --out $(DEMO_DIR)/segmentation
	$(ONESHOT) map build --dataset $(DEMO_DIR)/urban-loop/sequences/00 --sensor vlp16 --out $(DEMO_DIR)/urban-loop.map
	$(ONESHOT) localize --map $(DEMO_DIR)/urban-loop.map --dataset $(DEMO_DIR)/urban-loop/sequences/01 --sensor vlp16 \
	    --out $(DEMO_DIR)/results.jsonl
	$(ONESHOT) eval localization --gt $(DEMO_DIR)/urban-loop/sequences/01 --results $(DEMO_DIR)/results.jsonl \
	    --out $(DEMO_DIR)/localization

## bench: every benchmark, one table
bench: ort
	scripts/bench.sh
