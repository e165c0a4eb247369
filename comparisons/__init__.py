"""The comparison layer: campaigns, their executor and cache, analysis,
verdicts, figures and the report; the work-precision bench and the stress
test.  Backends arrive as a registry from the caller (the top layer).

May import: dgem, baselines, comparisons.
"""
