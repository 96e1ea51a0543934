"""Benchmarks (`rollrace bench`): each prints its figures against a baseline measured in the
same run. Speed goals live here, never in the test suite."""
