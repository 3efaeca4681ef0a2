"""Watching the twin: the live Viser viewer and the Rerun recording, fed from the run's events.

Entry point for the runtime: `viewer.sinks.start_sinks(args, bus, control, world)`; every sink
builds on `viewer.sink.Sink`. The sinks run in their own process (viewer.process_host,
viewer.sink_child) so they never take the loop's GIL.
"""
