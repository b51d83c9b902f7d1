"""The embedder: builds (or loads) the run's action embeddings and serves them on the bus."""
