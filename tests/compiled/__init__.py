"""Tests of the compiled control core (allocator._core) against the numpy oracle."""
