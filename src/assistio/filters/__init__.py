"""Filters that ship with the core, registered as `assistio.filters` entry points."""
