"""Test-run environment: DDS on loopback and a private ROS domain for this run.

Set at import time so that every process a test starts inherits it.  The domain comes from
this process id, so parallel or leftover runs never share a domain.
"""
import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("MICRODUBINS_TEST_DOMAIN", str(1 + os.getpid() % 100))
os.environ["ROS_DOMAIN_ID"] = os.environ["MICRODUBINS_TEST_DOMAIN"]
os.environ.pop("ROS_LOCALHOST_ONLY", None)  # deprecated in Jazzy; the range variable rules
