"""The ``pcv`` command."""
