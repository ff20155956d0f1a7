"""Monolithic reference simulator, MCAP recorder and replayer, observer swap tool and comparison report."""
