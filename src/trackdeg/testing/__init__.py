"""Generators of synthetic networks and stored runs, for tests, benchmarks and demos
(``trackdeg synth``). Nothing in the service path imports this package."""
