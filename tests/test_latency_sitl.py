"""Late vision over MAVLink: the lockstep SITL delays its vision messages by
VIS_LATENCY_MS and stamps them with their capture time; the autopilot, with the
latency as its fusion delay, fuses them at that time.  Errors are measured against
the SITL's ground truth (its TRUTH message, in the flight log's truth columns), since
the logged vision is late too."""

from quadpilot.autopilot import Autopilot
from quadpilot.estimate.kalman import PAPER_INITIAL_ERROR
from quadpilot.link.connection import VehicleLink
from quadpilot.link.profiles import SITL
from quadpilot.loop import FlightLoop
from quadpilot.metrics import tracking_metrics

DURATION_S = 20.0
WALL_BOUND_S = 120.0
LATENCY_MS = 60.0
LATENCY_FACTOR = 1.5  # compensated steady rms vs none, as in-process
UNCOMPENSATED_WORSE = 3.0


def _fly(lockstep_sitl, gains, latency_ms, fusion_delay_s):
    """Steady metrics of the spiral from the truth the flight log carries (the SITL's
    TRUTH message of each tick); also the estimator's late count."""
    with lockstep_sitl(VIS_LATENCY_MS=latency_ms) as (_, _, url):
        link = VehicleLink(url, SITL)
        link.open(heartbeat_timeout_s=10.0)
        autopilot = Autopilot(gains, "spiral", initial_offset=PAPER_INITIAL_ERROR,
                              fusion_delay_s=fusion_delay_s)  # fmt: skip
        loop = FlightLoop(link, autopilot)
        try:
            loop.start()
            loop.run(DURATION_S, WALL_BOUND_S)
            loop.finish()
        finally:
            link.close()
    record = loop.record()
    assert record.metrics_source == "truth"  # every tracked tick has the SITL's truth
    tracking = record.state == "tracking"
    t = record.columns["t_s"][tracking]
    m = tracking_metrics(t, record.series("truth_", "XYZ")[tracking],
                         record.series("ref_", "XYZ")[tracking])  # fmt: skip
    return m, autopilot.estimator.late


def test_late_vision_over_mavlink_is_fused_at_its_capture_time(committed_gains, lockstep_sitl):
    gains = committed_gains("direct-2int")
    on_time, _ = _fly(lockstep_sitl, gains, 0.0, 0.0)
    compensated, late = _fly(lockstep_sitl, gains, LATENCY_MS, LATENCY_MS * 1e-3)
    uncompensated, _ = _fly(lockstep_sitl, gains, LATENCY_MS, 0.0)
    assert late == 0  # every vision message arrived within the fusion delay
    assert compensated.steady_rms_error_m <= LATENCY_FACTOR * on_time.steady_rms_error_m
    assert compensated.steady_max_error_m < 0.01
    rms = uncompensated.steady_rms_error_m
    assert rms is None or rms > UNCOMPENSATED_WORSE * compensated.steady_rms_error_m
