# The synthetic room without people: the static baseline for the same camera path.
synth:
  actors: 0
