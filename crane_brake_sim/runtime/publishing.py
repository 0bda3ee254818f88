"""Publishing a run: each queued sample once, when the clock reaches it; status; events.

The loop hands :meth:`Publisher.publish_due` the clock instant it advanced to; every queued
sample up to that instant goes out through the sink (the ROS publishers) and into the run's
MCAP file (the same bytes), the summary accumulator is fed with it, and the model events that
became due are logged. ``status`` is stamped with the instant of the last published sample, at
most one per instant. No ROS here: the sink does the ROS part.
"""
from __future__ import annotations

from crane_brake_sim.model.telemetry import PHASE_NAMES
from crane_brake_sim.recording.node_interface import sample_stamp_ns
from crane_brake_sim.runtime.run import flat_summary

EVENT_LOG_KINDS = {"stop", "held", "limit_switch", "chatter", "reverse", "slack", "taut",
                   "outcome"}


class Publisher:
    """Publishes runs through ``sink`` (see the module docstring)."""

    def __init__(self, sink, log, runtime_status):
        self.sink = sink
        self.log = log
        self.runtime_status = runtime_status   # run -> the real-time dict of status
        self.tick_samples = 0                  # samples published in the current tick
        # a second consumer of every published message (the Foxglove server), or None:
        # write_sample(datas, stamp), write(topic, data, stamp), clock(ns); never blocks
        self.mirror = None
        # called with (run, tel, k0, k1, measurements) for each published block, in this
        # thread (the fieldbus gateway's input image, from values, not bytes): keep them cheap
        self.observers: list = []

    # ------------------------------------------------------------------ samples
    def publish_due(self, run, now_s: float) -> int:
        """Publish every queued sample whose instant has come; returns the first stamp or -1."""
        first = -1
        due = now_s + 1e-9
        k0 = k1 = 0
        while True:
            if run.cur is None:
                if not run.blocks:
                    break
                run.cur, events = run.blocks.popleft()
                run.pending_events.extend(events)
                run.cur_k = 0
            tel, k0 = run.cur, run.cur_k
            times = tel.time_s
            n = len(tel)
            k1 = k0
            while k1 < n and times[k1] <= due:
                k1 += 1
            if k1 > k0:
                ns = self._publish_samples(run, tel, k0, k1)
                if first < 0:
                    first = ns
            run.cur_k = k1
            if k1 < n:
                break
            run.cur = None
            if k1 > k0:
                self._release(run, tel, k0, k1, due)
        if run.cur is not None:
            self._release(run, run.cur, k0, k1, due)
        elif run.pending_events and run.last_block is not None:
            self._release(run, run.last_block, 0, 0, due)
        return first

    def _publish_samples(self, run, tel, k0: int, k1: int) -> int:
        measured = run.sensors.measure(tel, k0, k1)
        for observer in self.observers:   # (first: a fieldbus controller's image is out now)
            observer.on_samples(run, tel, k0, k1, measured)
        if run.encoder is not None:
            encoded = run.encoder.encode_block(tel, run.origin_ns, k0, k1)
        else:
            encoded = self.sink.serialize_samples(tel, run.origin_ns, k0, k1)
        sensed = run.sensor_encoder.encode_block(measured, run.origin_ns)
        recording = run.recording
        mirror = self.mirror
        names = self.sink.sample_topic_names   # the model's topics, then the sensors'
        publish = self.sink.publish_sample
        stamps = run.topic_stamps
        if stamps is None:
            stamps = run.topic_stamps = [-1] * len(names)
        n_model = len(names) - len(sensed[0][1]) if sensed else len(names)
        summary = lambda: flat_summary(run.acc.as_dict())  # noqa: E731 - only on a split
        for k, ((ns, datas), (_, sensor_datas)) in enumerate(zip(encoded, sensed), k0):
            datas = datas + sensor_datas
            publish(datas)
            if recording is not None:
                recording.write_sample(names, datas, ns, float(tel.time_s[k]), summary)
                recording = run.recording
            if mirror is not None:
                mirror.write_sample(datas, ns)
            for j, data in enumerate(sensor_datas, n_model):  # (a dropout publishes nothing)
                if data is not None:
                    stamps[j] = ns
        if encoded:
            stamps[:n_model] = [encoded[-1][0]] * n_model
        self.tick_samples += k1 - k0
        run.stats.samples += k1 - k0
        return encoded[0][0] if encoded else -1

    def _release(self, run, tel, k0: int, k1: int, due: float) -> None:
        """Feed the published samples [k0, k1) and the events up to ``due`` to the summary."""
        pending = run.pending_events
        n = 0
        while n < len(pending) and pending[n].time_s <= due:
            n += 1
        now_events = pending[:n]
        del pending[:n]
        run.released_s = max(run.released_s, due)
        if k1 > k0:
            part = tel if (k0 == 0 and k1 == len(tel)) else tel.take(slice(k0, k1))
            run.acc.update(part, now_events)
            if run.finality is not None:
                # (the next periodic status says when it became final: final_at_s; no status
                # of its own, the status cadence stays as it was)
                outcome = next((ev.subject for ev in reversed(now_events)
                                if ev.kind == "outcome"), run.outcome)
                run.finality.update(part, drive_holding=outcome == "drive_holding")
        elif now_events:
            run.acc.update(tel.take(slice(0, 0)), now_events)
        for ev in now_events:
            self._on_event(run, ev)
        if k1 > k0:
            run.last_block, run.last_k = tel, k1 - 1
            run.published_s = float(tel.time_s[k1 - 1])
            phase = PHASE_NAMES.get(int(tel.phase[k1 - 1]), "?")
            if phase != run.phase:
                run.phase = phase
                self.publish_status(run)

    def _on_event(self, run, ev) -> None:
        if ev.kind in EVENT_LOG_KINDS:
            subject = ev.subject or "(none)"   # an outcome that no longer holds
            self.log.info(f"run {run.index}: {ev.kind} {subject} at t = {ev.time_s:.6f} s"
                          + (f" ({ev.detail})" if ev.detail else ""))
        if ev.kind == "brakes_dropped" and run.commands is not None:
            run.commands.on_brakes_dropped()
        if ev.kind == "outcome":
            run.outcome = ev.subject
            run.status_due = True
            if run.recording is not None:
                run.recording.record_event("outcome")
        if ev.kind == "limit_switch" and run.commands is not None:
            run.commands.on_stop(float(ev.time_s), "limit_switch")
        if ev.kind == "limit_switch" and run.stop is None:
            run.stop = {"source": "limit_switch", "model_time_s": float(ev.time_s),
                        "stamp_ns": sample_stamp_ns(run.origin_ns, ev.time_s),
                        "detail": ev.detail}
            run.last_stop_report = f"limit switch stop ({ev.detail}) at t = {ev.time_s:.6f} s"
            if run.recording is not None:
                run.recording.record_event("limit switch")

    # ------------------------------------------------------------------ status
    def publish_status(self, run, now_ns: int | None = None) -> None:
        """Publish ``status`` for the last published sample, stamped with its instant.

        At most one status per sample instant: if that instant has one already (e.g. a stop,
        a phase change and the periodic status in one tick, or no sample yet right after the
        hand-over) the status is held back and goes out with the next sample (``status_due``).
        A run whose model failed publishes no samples any more; its status is stamped with the
        clock's latest sample-grid instant instead (``now_ns``).
        """
        tel, k = run.last_block, run.last_k
        if tel is None:
            run.status_due = True
            return
        ns = sample_stamp_ns(run.origin_ns, float(tel.time_s[k]))
        if ns <= run.status_ns and run.error and now_ns is not None:
            ns = run.origin_ns + (now_ns - run.origin_ns) // run.period_ns * run.period_ns
        if ns <= run.status_ns:
            run.status_due = True
            return
        run.status_due = False
        run.status_ns = ns
        data = self.sink.publish_status(tel, k, ns, run.acc.as_dict(), self.runtime_status(run))
        if run.recorder is not None:
            run.recorder.write(self.sink.status_topic_name, data, ns, ns)
        if self.mirror is not None:
            self.mirror.write(self.sink.status_topic_name, data, ns)
