"""rollrace controller: model, tracks, raceline, MPC, plants, loop, laps."""
