"""The physics core: the double-periodic wheel/track model of Sadri, Lu & Steenbergen (2019).

Pure functions and small frozen dataclasses in SI units. This layer imports numpy, scipy, the
standard library and :mod:`trackdeg.errors` / :mod:`trackdeg.units` only (a test checks the
import graph); nothing here reads files, touches a database or knows an orchestrator.
"""
