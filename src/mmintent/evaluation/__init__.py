"""Evaluation: the metrics, evaluating a model folder on a Parquet file, and the plots."""
