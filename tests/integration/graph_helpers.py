"""Small helpers shared by the tests that start ROS 2 processes."""
import time


def wait_for(pred, timeout, step=0.02):
    """Poll ``pred`` until it is true or ``timeout`` seconds pass; returns its last value."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return bool(pred())
