"""The test suite (a package, so tests/sim never shadows the real sim package)."""
