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

.PHONY: all build test test-rerun test-aarch64 demo bench ort lint lint-rerun model model-test train-env driver-env fusion-model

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

## driver-env: the Python driver's venv (.venv-iox, PyPI iceoryx2==0.10.0, git-ignored)
VENV_IOX := $(CURDIR)/.venv-iox
$(VENV_IOX)/.installed:
	$(PYTHON) -m venv $(VENV_IOX)
	$(VENV_IOX)/bin/pip install --disable-pip-version-check iceoryx2==0.10.0
	touch $@

driver-env: $(VENV_IOX)/.installed

## test: every test (formatting and lints first; the Python driver test needs driver-env)
test: ort lint
	@$(MAKE) driver-env || echo "skipping the Python driver test: could not build .venv-iox"
	$(CARGO) test --workspace
	$(MAKE) test-rerun
	$(MAKE) model-test

## test-rerun: `oneshot localize --rerun` (feature `rerun`, ~200 extra crates: ~10 min cold on 2 free cores)
test-rerun: ort
	$(CARGO) test -p oneshot --features rerun --test localize_rerun

## test-aarch64: the library tests (oneshot, oneshot-frames) and the segmenter's allocation test built for aarch64
## and run under qemu-user: the NEON code paths and the segmenter's output bit for bit as on x86-64. Needs Debian's qemu-user,
## gcc-aarch64-linux-gnu and libc6-dev-arm64-cross, and `rustup target add aarch64-unknown-linux-gnu`; not part
## of `test` (CI has no emulator). The ONNX Runtime tests are skipped: the aarch64 wheel's library crashes
## under qemu-user 7.2 (signal 11 in its first session).
AARCH64 := aarch64-unknown-linux-gnu
test-aarch64:
	@command -v qemu-aarch64 >/dev/null && command -v aarch64-linux-gnu-gcc >/dev/null \
	    && rustup target list --installed 2>/dev/null | grep -qx $(AARCH64) \
	    || { echo "error: test-aarch64 needs qemu-aarch64 (apt install qemu-user), aarch64-linux-gnu-gcc (apt install gcc-aarch64-linux-gnu libc6-dev-arm64-cross) and the Rust target (rustup target add $(AARCH64))" >&2; exit 2; }
	CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64 -L /usr/aarch64-linux-gnu" \
	    $(CARGO) test --release --target $(AARCH64) -p oneshot -p oneshot-frames --lib -- --skip describe::onnx:: --skip describe::fused::
	CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_RUNNER="qemu-aarch64 -L /usr/aarch64-linux-gnu" \
	    $(CARGO) test --release --target $(AARCH64) -p oneshot --test segment_alloc

## lint-rerun: clippy on the `rerun` feature's code
lint-rerun:
	$(CARGO) clippy -p oneshot --features rerun --all-targets -- -D warnings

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
bench: ort build
	@test -f $(DEMO_DIR)/urban-loop.map || $(MAKE) demo
	@test -f $(DEMO_DIR)/urban-loop-edge.map || $(ONESHOT) map build --dataset $(DEMO_DIR)/urban-loop/sequences/00 \
	    --sensor vlp16 --model models/edge.onnx --out $(DEMO_DIR)/urban-loop-edge.map
	ONESHOT_BENCH_LEARNED_MAP=$(DEMO_DIR)/urban-loop-edge.map scripts/bench.sh

## model: train the descriptors from scratch (models/edge.onnx = edge-v4, the default; edge-v3.onnx, its
## width-3 comparison; segmap.onnx; model cards' data). `--foliage per-ray`: the simulator's version-1
## foliage, which the shipped models were trained on (README, "Foliage")
VENV_TRAIN := $(CURDIR)/.venv-train
MODEL_DATA ?= out/model-data
$(VENV_TRAIN)/.installed: models/requirements.txt
	$(PYTHON) -m venv $(VENV_TRAIN)
	$(VENV_TRAIN)/bin/pip install --no-cache-dir --disable-pip-version-check -r models/requirements.txt \
	    || { rm -rf $(VENV_TRAIN); echo "error: pip could not install models/requirements.txt into $(VENV_TRAIN) (removed the partial environment)" >&2; exit 1; }
	touch $@

## train-env: the pinned training environment (.venv-train, ~2.8 GB download)
train-env: $(VENV_TRAIN)/.installed

model: $(VENV_TRAIN)/.installed build
	$(ONESHOT) sim --foliage per-ray --preset urban-loop --seed 5 --scale 0.3 --out $(MODEL_DATA)/s5
	$(ONESHOT) sim --foliage per-ray --preset urban-loop --seed 2 --out $(MODEL_DATA)/s2
	$(ONESHOT) sim --foliage per-ray --preset urban-loop --seed 3 --scale 0.5 --out $(MODEL_DATA)/s3
	$(ONESHOT) sim --foliage per-ray --preset suburb --seed 6 --scale 0.5 --out $(MODEL_DATA)/s6
	$(ONESHOT) sim --foliage per-ray --preset suburb --seed 7 --scale 0.3 --out $(MODEL_DATA)/s7
	$(ONESHOT) sim --foliage per-ray --preset urban-loop --seed 11 --scale 0.3 --out $(MODEL_DATA)/v11
	for w in s5 s2 s3 s6 s7 v11; do $(ONESHOT) dataset segments --dataset $(MODEL_DATA)/$$w/sequences/00 $(MODEL_DATA)/$$w/sequences/01 \
	    --out $(MODEL_DATA)/$$w.seg || exit 1; done
	cd models && $(VENV_TRAIN)/bin/python -m oneshot_models.train --arch edge --train ../$(MODEL_DATA)/s5.seg ../$(MODEL_DATA)/s2.seg \
	    ../$(MODEL_DATA)/s3.seg ../$(MODEL_DATA)/s6.seg --val ../$(MODEL_DATA)/v11.seg ../$(MODEL_DATA)/s7.seg --out edge-v3.onnx \
	    --epochs 14 --steps-per-epoch 200 --warmup-epochs 11 --p 32 --k 4 --lr 5e-4 --cosine --val-segments 3000 --time-limit-s 2280
	cd models && $(VENV_TRAIN)/bin/python -m oneshot_models.train --arch edge-height --train ../$(MODEL_DATA)/s5.seg ../$(MODEL_DATA)/s2.seg \
	    ../$(MODEL_DATA)/s3.seg ../$(MODEL_DATA)/s6.seg --val ../$(MODEL_DATA)/v11.seg ../$(MODEL_DATA)/s7.seg --out edge.onnx \
	    --epochs 14 --steps-per-epoch 200 --warmup-epochs 11 --p 32 --k 4 --lr 5e-4 --cosine --val-segments 3000 --time-limit-s 2280
	cd models && $(VENV_TRAIN)/bin/python -m oneshot_models.train --arch segmap --train ../$(MODEL_DATA)/s5.seg ../$(MODEL_DATA)/s2.seg \
	    --val ../$(MODEL_DATA)/s7.seg --out segmap.onnx --epochs 6 --steps-per-epoch 80 --warmup-epochs 5 --val-segments 1000 --time-limit-s 600

## fusion-model: the fused LiDAR-vision descriptor and its baselines from scratch
## (models/fused.onnx, lidar.onnx, vision.onnx; needs models/edge.onnx, its LiDAR trunk: edge-v4, 5 scales;
## the shipped files were made by this target, models/fused.md; `--foliage per-ray` as for `model`)
FUSION_DATA ?= out/fusion-data
fusion-model: $(VENV_TRAIN)/.installed build
	$(ONESHOT) sim --foliage per-ray --preset urban-loop --seed 5 --scale 0.1 --camera --out $(FUSION_DATA)/s5
	$(ONESHOT) sim --foliage per-ray --preset urban-loop --seed 2 --scale 0.2 --camera --out $(FUSION_DATA)/s2
	$(ONESHOT) sim --foliage per-ray --preset urban-loop --seed 3 --scale 0.05 --camera --out $(FUSION_DATA)/s3
	$(ONESHOT) sim --foliage per-ray --preset urban-loop --seed 4 --scale 0.2 --camera --out $(FUSION_DATA)/s4
	for w in s5 s2 s3 s4; do $(ONESHOT) dataset segments --dataset $(FUSION_DATA)/$$w/sequences/00 $(FUSION_DATA)/$$w/sequences/01 \
	    --out $(FUSION_DATA)/$$w.seg --patches $(FUSION_DATA)/$$w.patch || exit 1; done
	cd models && $(VENV_TRAIN)/bin/python -m oneshot_models.fusion --train ../$(FUSION_DATA)/s5.seg ../$(FUSION_DATA)/s2.seg ../$(FUSION_DATA)/s3.seg \
	    --train-patches ../$(FUSION_DATA)/s5.patch ../$(FUSION_DATA)/s2.patch ../$(FUSION_DATA)/s3.patch \
	    --val ../$(FUSION_DATA)/s4.seg --val-patches ../$(FUSION_DATA)/s4.patch --out-dir . \
	    --epochs 12 --warmup-epochs 6 --steps-per-epoch 60 --fused-epochs 12 --fused-lr 1e-3

## model-test: the Python tests (one training step, export, parity), when .venv-train exists
model-test:
	@if [ -f $(VENV_TRAIN)/.installed ]; then cd models && $(VENV_TRAIN)/bin/python -m unittest discover -s tests; \
	else echo "skipping Python model tests: no .venv-train (make train-env)"; fi
