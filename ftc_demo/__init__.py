"""``./run-demo``: simulator + service + monitor with a fault injected, summary and PNG report."""
