"""The vehicle's flight log in PX4's ULog format (flightstack/log/ulog.py: the format;
flightstack/log/topics.py: the status record as PX4's topics)."""
