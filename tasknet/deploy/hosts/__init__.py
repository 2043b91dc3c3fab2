"""Emulated hosts: a placement as data, network namespaces, relays."""
