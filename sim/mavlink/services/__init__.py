"""Vehicle-side MAVLink microservices, one module each (like MAVSDK's ``*_server`` plugins).

Each service reads decoded messages and answers through the vehicle's encoder; none of
them touches a socket or reads a clock.
"""
