"""Placeholder."""

ARTEFACT = "elliptic.png"
OPTIONAL = True
