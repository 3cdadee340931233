"""The test bench: a DART multibody plant that emulates the motor drivers.

The allocator never imports this package; it may import the allocator.
"""
