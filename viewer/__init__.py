"""Watching the twin: the live Viser viewer and the Rerun recording, fed from the run's events.

The commands layer hands the runtime a `viewer.sinks.SinkLauncher(SinkRequest)` (a
twin.interfaces.SinkStarter), or calls `viewer.sinks.start_sinks` itself; every sink builds on
`viewer.sink.Sink`. The sinks run in their own process (viewer.process_host,
viewer.sink_child) so they never take the loop's GIL.
"""
