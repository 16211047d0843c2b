"""Driving styles: the rule-based classifier that tags every action, the per-trace labels, and the
per-style statistics of a tagged table."""
