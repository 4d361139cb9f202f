"""The mutation check: deliberate mistakes the test-suite must catch (see run.py)."""
