"""Loopback ports and endpoints for tests (the product's own helpers)."""

from vehicle_link.loopback import free_port, free_port_block, zenoh_endpoint

__all__ = ["free_port", "free_port_block", "zenoh_endpoint"]
