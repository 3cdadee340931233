"""The allocator node over Zenoh: frame rules, health, waits, drive client, Zenoh config."""
