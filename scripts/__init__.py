"""Entry points of the `mob` command; no logic lives here."""
