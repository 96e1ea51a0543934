"""Plants the loop drives, behind one interface (base): bicycle, four-wheel and MuJoCo simulators."""
