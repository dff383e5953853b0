"""Configs: YAML parsed once, at the edge, into immutable, validated objects (robot, observer)."""
