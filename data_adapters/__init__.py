"""Readers that turn raw driving data (highD, OpenACC, generic pairs, synthetic highD) into
the canonical Polars tables of `data_adapters.schema`. Never imports `aa_viz`."""
