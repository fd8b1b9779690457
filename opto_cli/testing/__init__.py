"""Test support that ships on purpose: a fake robot and synthetic study data.

Not used by any command at run time. It is installed so that the project's tests, its
benchmarks and a lab's own checks (a pipeline run on made-up sessions before real ones exist)
can build sessions and studies the same way.
"""
