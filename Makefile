# hoikit: `make demo` and `make test` set everything up on a fresh machine, then run.
PY      ?= python3
VENV    := .venv
VPY     := $(VENV)/bin/python
STAMP   := $(VENV)/.installed
OUT     ?= out

.PHONY: setup demo test bench template clean

GL_PKGS := libegl1 libgl1-mesa-dri libegl-mesa0
# Headless Chromium for the HTML report tests (tests/report); they skip without it.
BROWSER_PKGS := chromium

$(STAMP): pyproject.toml constraints.txt
	@# Headless OpenGL (EGL + Mesa) for hoikit.render.gl: installed when missing and root, else the apt line is printed.
	@if ! ldconfig -p | grep -q 'libEGL.so.1' || ! ls /usr/share/glvnd/egl_vendor.d/*mesa*.json >/dev/null 2>&1; then \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq $(GL_PKGS); \
	  else echo "hoikit: OpenGL rendering needs: sudo apt-get install -y $(GL_PKGS)"; fi; fi
	@# Headless Chromium for the report tests: installed when missing and root, else the apt line is printed.
	@if ! command -v chromium >/dev/null 2>&1; then \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq $(BROWSER_PKGS); \
	  else echo "hoikit: the HTML report tests need: sudo apt-get install -y $(BROWSER_PKGS)"; fi; fi
	test -x $(VPY) || $(PY) -m venv $(VENV)
	$(VPY) -m pip install -q -c constraints.txt -e '.[dev,bench,mediapipe]'
	touch $(STAMP)

setup: $(STAMP)

# The main job on the built-in default: a small held-out synthetic HOI set (object families and
# seeds unseen in training), the shipped da_pose model on it, one self-contained HTML report.
demo: $(STAMP)
	$(VENV)/bin/hoikit hand demo --out $(OUT)/hand_demo
	$(VENV)/bin/hoikit data generate --preset paired --num 16 --out $(OUT)/demo/data --seed 7 --no-progress \
	  --set image_size=128 --set sdf=false --set object_seed=1 --set 'families=["ellipsoid","bowl","torus"]'
	$(VENV)/bin/hoikit eval da-pose --ckpt shipped --data $(OUT)/demo/data --out $(OUT)/demo/da_pose --report 8
	@# seed 001: the shipped RGB-D model on held-out RGB-D frames (unseen objects): meshes, contact maps, metrics
	$(VENV)/bin/hoikit data generate --preset rgbd --num 4 --out $(OUT)/demo/rgbd --seed 11 --no-progress \
	  --set image_size=128 --set object_seed=1
	$(VENV)/bin/hoikit eval rgbd-recon --ckpt shipped --data $(OUT)/demo/rgbd --out $(OUT)/demo/rgbd_recon --report 4 \
	  --samples 10000 --resolution 96
	@# seed 002: the shipped neural hand model from 8 novel views, and the shipped seq0 hand and mug
	@# models fitted to a frame they were not trained on (3 views fitted, 5 held out; the strip shows one
	@# held-out view; --no-novel-views skips scoring all five: a 192 px view of the neural fields takes 1-2 min of one CPU thread;
	@# --strip-downsample 2 renders the strip's 8 views at 96 px, a quarter of the rays)
	$(VENV)/bin/hoikit data generate --preset multiview --num 1 --out $(OUT)/demo/mv_hand --seed 0 --no-progress \
	  --set image_size=96 --set content=hand
	$(VENV)/bin/hoikit render sparse-view --model shipped:hand --pose $(OUT)/demo/mv_hand --camera turntable:8 --size 96 \
	  --out $(OUT)/demo/sparse_view_turntable
	$(VENV)/bin/hoikit data generate --preset sequence --num 16 --out $(OUT)/demo/seq0 --seed 0 --no-progress \
	  --set paired=true --set image_size=192
	$(VENV)/bin/hoikit fit sparse-view --data $(OUT)/demo/seq0 --index 3 --model shipped:seq0-hand \
	  --object-model shipped:seq0-object --out $(OUT)/demo/sparse_view_fit --iterations 40 --no-novel-views \
	  --strip-downsample 2
	$(VENV)/bin/hoikit report combine --out $(OUT)/demo/report.html --title "hoikit demo" \
	  --subtitle "the three pipelines' shipped models on held-out synthetic data" \
	  $(OUT)/demo/da_pose $(OUT)/demo/rgbd_recon $(OUT)/demo/sparse_view_turntable $(OUT)/demo/sparse_view_fit
	@echo "hoikit demo: open $(OUT)/demo/report.html (every pipeline on one page)"

test: $(STAMP)
	$(VPY) -m pytest -n 2 -q tests

bench: $(STAMP)
	for f in benchmarks/bm_*.py; do echo "== $$f"; $(VPY) $$f || exit 1; done

# Regenerate the built-in hand template asset (deterministic).
template: $(STAMP)
	$(VPY) -m hoikit.hand.template.build

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache
