"""Value types <-> protobuf messages of ``proto/`` (the wire contract), key expressions."""
