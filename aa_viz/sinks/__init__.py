"""Sinks: what people look at, drawn from the run's tables. Rerun recordings and scenes, report
figures, the HTML building blocks, the explorer's data views and the one colour palette."""
