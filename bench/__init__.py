"""Benchmarks: ``make bench`` runs every ``bench/bench_*.py`` module's ``main()``; each prints tables."""
