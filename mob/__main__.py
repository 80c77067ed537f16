"""`python -m mob` runs the `mob` command."""

from mob.scripts.cli import app

if __name__ == "__main__":
    app()
