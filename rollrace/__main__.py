"""`python -m rollrace`: the same command line as `rollrace`."""

from rollrace.cli import app

app(prog_name="rollrace")
