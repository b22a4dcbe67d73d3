"""The hysteresis operators of docs/hysteresis.md in numpy (play, PI, asymmetric PI, Preisach, Everett,
creep): the Python twins of the C++ front end, used by identification and the lab simulator."""
