# Sensor → actuator latency of a realtime trailer run, from its MCAP (scripts/bench-realtime-link).
import sys, json
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
path = sys.argv[1]
stamps = {"/trailer/state": {}, "/actuator/applied": {}}
with open(path, "rb") as f:
    r = make_reader(f, decoder_factories=[DecoderFactory()])
    for schema, channel, message, msg in r.iter_decoded_messages(topics=list(stamps)):
        h = msg.header
        ns = h.stamp.sec * 1_000_000_000 + h.stamp.nanosec
        stamps[channel.topic].setdefault(h.tick, ns)
lat = sorted((a - stamps["/trailer/state"][t]) / 1000 for t, a in stamps["/actuator/applied"].items() if t in stamps["/trailer/state"])
q = lambda p: lat[min(len(lat) - 1, int(p * len(lat)))]
print(json.dumps({"ticks": len(stamps["/trailer/state"]), "answered": len(lat), "p50_us": round(q(0.5), 1), "p99_us": round(q(0.99), 1), "max_us": round(lat[-1], 1)}))
