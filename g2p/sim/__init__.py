"""Simulator backends. ``planar``: analytic wall world and discrete motion for tests and
benchmarks; the embedded and habitat backends follow the protocol in ../shared/DESIGN.md."""
