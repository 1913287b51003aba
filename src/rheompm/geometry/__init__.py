"""Geometry: mesh bodies, particle sampling, rigid colliders and their motion, reconstructed surfaces."""
