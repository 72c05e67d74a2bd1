"""Shared node infrastructure: the parameter mechanism, node start and stop, the parameter CLI.

Every node package depends on this one and it depends on none of them (see
``docs/architecture.md``).
"""
