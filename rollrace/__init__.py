"""rollrace's entry package: the command line (cli), the benchmarks (bench) and the
composition root that builds the served app with the web UI mounted (app)."""
