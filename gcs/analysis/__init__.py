"""Ground-side analysis: the paper's metrics, joining the logs, comparisons, reports and figures."""
