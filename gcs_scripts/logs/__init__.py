"""Flight logs and their analysis: tlogs, time series, figures, CSV and metrics."""
