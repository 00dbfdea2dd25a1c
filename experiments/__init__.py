"""The ``flexobs`` command line, the paper reproduction and the reports."""
