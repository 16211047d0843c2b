"""Data layer: read a source into car-following traces (ingest, extraction), batch them as padded
tensors, and split them into train / validation / test."""
