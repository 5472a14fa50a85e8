"""Performance benchmarks of aerosonde-ftc (not part of the test suite): python -m benchmarks."""
