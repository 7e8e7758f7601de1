"""Object motion models, measurement hygiene and trackers."""
