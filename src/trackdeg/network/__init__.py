"""The pure network domain: measured track profiles and traffic as types, hotspot detection,
the N1/N2/N3 sections built from them, and the ranking of hotspots by yearly dissipation.

Imports :mod:`trackdeg.core` and the standard library, numpy and scipy only: no file, no store.
"""
