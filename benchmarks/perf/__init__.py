"""Speed benchmarks. Each prints one JSON object: baseline time, fast time, their ratio, the machine."""
