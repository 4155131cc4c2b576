"""Frisch clients: Python client, ``frisch`` CLI, load generator, benchmarks.

Speaks only the wire format (:mod:`wire`); never imports ``service``.
"""
