"""Headless simulator of the FACT lab: a kinematic Fetch, a seated participant, the
experimenter at the storage desk and a scripted teleoperator, plus FACT synthesis.

Everything is deterministic given a seed and steps much faster than real time.
The main entry points are `SimWorld` (world.py), `ParticipantProfile`
(participant.py), `ScriptedTeleoperator` (teleoperator.py), `synthesize`
(synth.py) and `SimBackend` (backend.py: the simulated robot behind the
bridge); import them from their modules. Closed-loop studies, which drive the
console against this simulator, are `server.studies`.
"""
