"""Where the tests find the data the Rust tests carry."""

from pathlib import Path

CRATES = Path(__file__).resolve().parents[2]
DATA = CRATES / "dtqn-envs" / "tests" / "data"
SHARED = CRATES.parent.parent / "shared" / "conformance"
