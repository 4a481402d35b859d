"""Benchmarks: ``make bench`` runs every ``bench/bench_*.py`` ``main()``; each prints tables."""
