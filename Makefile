# The two commands of the README. Both install what is missing first (scripts/setup.sh,
# idempotent: seconds once done).
.PHONY: run test setup bench

setup:
	bash scripts/setup.sh

# Main job: train with the deep GA on the embedded default configuration.
run: setup
	cargo run --release -- train

# The test suite (real ALE, real ROMs, real libtorch).
test: setup
	cargo test --release

# The bench also measures the plain ale-py + PyTorch loop it is compared with
# (scripts/alternative/setup.sh installs it in its own venv).
bench: setup
	bash scripts/alternative/setup.sh
	cargo run --release -- bench
