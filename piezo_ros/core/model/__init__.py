"""The stage model: parameters, hysteresis, discretisation, stage, clock-driven runner,
command validation and exact replay, vectorised over joints."""
