"""Run records -> reports/. Every figure printed names the run that produced it."""
