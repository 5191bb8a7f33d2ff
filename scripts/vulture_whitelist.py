"""Names vulture cannot see used (``make lint`` passes this file to vulture).

Each is called from outside Python's view: by Mitsuba, by a Jinja template, or by a user of the
public API (the Frame contract, docs/architecture.md). A name belongs here only with its caller.
"""

_ = object()

# Mitsuba calls these on a registered integrator (harness/frames/integrators.py)
_.aov_names
_.to_string

# the Frame contract: post-projective depth d = far/(far-near) (1 - near/z), and a Reflection's
# total time, for users of ssct (docs/architecture.md)
_.post_projective_depth
_.total_ms

# the path code 0 of diagnostics['path'] ("no ray"), which the report reads by name
# (harness/report/case_viewer.py's path styles)
_.PATH_NONE

# Mitsuba reads the incident direction of a SurfaceInteraction it is handed: an emitter's eval
# (harness/frames/environment.py)
_.wi
