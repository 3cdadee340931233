"""The wire contract of the pcv-allocator service: ``pcv.proto`` and its generated code.

``pcv_pb2`` is generated from ``pcv.proto`` by grpcio-tools (command in the
proto's header) and committed; ``tests/wire/test_messages.py`` regenerates it and fails
if the committed file differs. Use it through :mod:`allocator.wire.messages`, which
converts the messages to and from the library's values and checks them.
"""
