"""WPMEC message contract: topic names, QoS profiles and codecs between the core numpy state and standard common_interfaces messages."""
