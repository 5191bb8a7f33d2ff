"""The suites: bench, ablation, stability, temporal (+ accumulation) and the CI gate. Each returns a document; report/ writes the pages."""
