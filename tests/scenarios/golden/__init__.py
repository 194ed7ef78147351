"""The golden scenario and its stored digest (test_golden.py)."""
