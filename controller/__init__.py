"""rollrace controller: the physics and control core (parameters, model, tracks, raceline, MPC,
robot, low level, plants, robot link, loop, laps). It imports nothing of the server or the UI."""
