"""MOKA's reasoning library: prompts, VLM requests, reply parsing and validation, the oracle,
in-context examples. Pure: no zenoh, no actors."""
