"""Recording every run: ``run.mcap`` (MCAP, JSON messages with their JSON Schemas; Foxglove's well-known schemas
where one fits) with the event log, the headless metrics and the scene in one run directory.

Modules: ``run`` (the run directory and ``RecordSpec``, what the flags ask for), ``recorder`` (snapshots, bearings,
camera views and events to topics; inline or on its own thread), ``sink`` (the MCAP file: chunks flushed on time,
size cap), ``messages`` (the topics, the project's messages and their schemas), ``foxglove`` (the well-known schemas
and their builders), ``codec`` (dataclasses to JSON and back, exactly), ``reader`` (``open_recording``,
``snapshots``, ``camera_frames``).
"""
