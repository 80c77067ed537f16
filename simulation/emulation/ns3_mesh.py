"""The emulator process: an ns-3 real-time 802.11s (HWMP) mesh that every host's packets cross.

    python -m mob.simulation.emulation.ns3_mesh RUN_DIR

One ns-3 node per host with a radio; each node's `MeshPointDevice` is bridged (`TapBridge`,
UseLocal mode) to a tap that `mob mesh up` moves into the host's network namespace once ns-3
has opened it. The channel's loss is a `MatrixPropagationLossModel` filled from our radio model
(`radio_link.LinkModel`) at the hosts' current positions; positions arrive as JSON datagrams
on `RUN_DIR/positions.sock` (a Unix socket: it crosses network namespaces). The loss updates
are applied inside the simulator by a C++ event every 50 ms, which also measures how far the
simulation lags real time. The process reports itself in `RUN_DIR/ns3.status.json` and exits
with status 4, loudly, when real time is lost.

ns-3 is GPL-2.0 and an optional extra (`pip install '.[mesh]'`): only this process imports it.
"""

from __future__ import annotations

import json
import logging
import math
import os
import signal
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from . import netns
from .positions import LinkOverride, PositionUpdate
from .radio_link import LinkModel
from .scenario import ResolvedRun
from .status import write_status

log = logging.getLogger(__name__)

EXIT_LAG = 4
TICK_MS = 50

_CPP = r"""
#include <atomic>
#include <mutex>
#include <vector>
#include <cstdio>
#include <cstring>
#include <sstream>
namespace mobemu {
struct LossUpdate { uint32_t a; uint32_t b; double db; };
struct MoveUpdate { uint32_t n; double x; double y; };
static std::mutex mu;
static std::vector<LossUpdate> pending_loss;
static std::vector<MoveUpdate> pending_move;
static std::vector<ns3::Ptr<ns3::MobilityModel>> mobs;
static ns3::Ptr<ns3::MatrixPropagationLossModel> loss_model;
static std::atomic<double> lag_now{0.0};
static std::atomic<double> lag_max{0.0};
static std::atomic<double> sim_s{0.0};
static std::atomic<bool> stop_flag{false};
static std::atomic<uint64_t> link_open{0};
static std::atomic<uint64_t> link_close{0};
void add_node(ns3::Ptr<ns3::MobilityModel> m) { mobs.push_back(m); }
void set_model(ns3::Ptr<ns3::MatrixPropagationLossModel> l) { loss_model = l; }
void push_loss(uint32_t a, uint32_t b, double db) {
  std::lock_guard<std::mutex> g(mu); pending_loss.push_back({a, b, db}); }
void push_move(uint32_t n, double x, double y) {
  std::lock_guard<std::mutex> g(mu); pending_move.push_back({n, x, y}); }
void request_stop() { stop_flag = true; }
double get_lag() { return lag_now.load(); }
double get_lag_max() { return lag_max.load(); }
double get_sim() { return sim_s.load(); }
uint64_t get_open() { return link_open.load(); }
uint64_t get_close() { return link_close.load(); }
void on_open(std::string ctx, ns3::Mac48Address a, ns3::Mac48Address b) { link_open++; }
void on_close(std::string ctx, ns3::Mac48Address a, ns3::Mac48Address b) { link_close++; }
void apply() {
  std::vector<LossUpdate> u; std::vector<MoveUpdate> m;
  { std::lock_guard<std::mutex> g(mu); u.swap(pending_loss); m.swap(pending_move); }
  for (auto& x : m) mobs[x.n]->SetPosition(ns3::Vector(x.x, x.y, 0.0));
  for (auto& x : u) loss_model->SetLoss(mobs[x.a], mobs[x.b], x.db, true);
}
void tick() {
  apply();
  auto impl = ns3::DynamicCast<ns3::RealtimeSimulatorImpl>(ns3::Simulator::GetImplementation());
  double now = ns3::Simulator::Now().GetSeconds();
  double lag = impl ? impl->RealtimeNow().GetSeconds() - now : 0.0;
  lag_now = lag; if (lag > lag_max) lag_max = lag;
  sim_s = now;
  if (stop_flag) { ns3::Simulator::Stop(); return; }
  ns3::Simulator::Schedule(ns3::MilliSeconds(%d), &tick);
}
// Captures: a pcap per radio of the frames it sends and the frames addressed to it, cut to
// SNAP bytes (headers: enough for mob mesh stats). ns-3's own pcaps keep every frame each
// radio overhears, whole: a 13-minute demo wrote 1.4 GB.
static const uint32_t SNAP = 160;
struct Cap { FILE* f; uint8_t mac[6]; };
static std::vector<Cap> caps;
static void cap_write(uint32_t n, ns3::Ptr<const ns3::Packet> p) {
  FILE* f = caps[n].f; if (!f) return;
  uint8_t buf[SNAP]; uint32_t size = p->GetSize(); uint32_t k = size < SNAP ? size : SNAP;
  p->CopyData(buf, k);
  int64_t us = ns3::Simulator::Now().GetMicroSeconds();
  uint32_t hdr[4] = {(uint32_t)(us / 1000000), (uint32_t)(us % 1000000), k, size};
  fwrite(hdr, 4, 4, f); fwrite(buf, 1, k, f);
}
void on_tx(uint32_t n, ns3::Ptr<const ns3::Packet> p, uint16_t freq, ns3::WifiTxVector v,
           ns3::MpduInfo m, uint16_t sta) { cap_write(n, p); }
void on_rx(uint32_t n, ns3::Ptr<const ns3::Packet> p, uint16_t freq, ns3::WifiTxVector v,
           ns3::MpduInfo m, ns3::SignalNoiseDbm s, uint16_t sta) {
  uint8_t h[10]; if (p->GetSize() < 10) return; p->CopyData(h, 10);
  if (memcmp(h + 4, caps[n].mac, 6) != 0) return;  // overheard: not for this radio
  cap_write(n, p);
}
void cap_open(uint32_t n, std::string path, uint64_t mac) {
  if (caps.size() <= n) caps.resize(n + 1, Cap{nullptr, {0}});
  FILE* f = fopen(path.c_str(), "wb");
  uint32_t gh[6] = {0xa1b2c3d4u, 0x00040002u, 0, 0, SNAP, 105};  // v2.4, LINKTYPE_IEEE802_11
  fwrite(gh, 4, 6, f);
  caps[n].f = f;
  for (int i = 0; i < 6; i++) caps[n].mac[i] = (uint8_t)(mac >> (8 * (5 - i)));
  std::ostringstream tx, rx;
  tx << "/NodeList/" << n << "/DeviceList/*/$ns3::WifiNetDevice/Phy/MonitorSnifferTx";
  rx << "/NodeList/" << n << "/DeviceList/*/$ns3::WifiNetDevice/Phy/MonitorSnifferRx";
  ns3::Config::ConnectWithoutContext(tx.str(), ns3::MakeBoundCallback(&on_tx, n));
  ns3::Config::ConnectWithoutContext(rx.str(), ns3::MakeBoundCallback(&on_rx, n));
}
void cap_close() { for (auto& c : caps) if (c.f) { fclose(c.f); c.f = nullptr; } }
void start() {
  ns3::Config::Connect("/NodeList/*/DeviceList/*/$ns3::dot11s::PeerManagementProtocol/LinkOpen",
                       ns3::MakeCallback(&on_open));
  ns3::Config::Connect("/NodeList/*/DeviceList/*/$ns3::dot11s::PeerManagementProtocol/LinkClose",
                       ns3::MakeCallback(&on_close));
  ns3::Simulator::Schedule(ns3::Seconds(0), &tick);
}
}
""".replace("%d", str(TICK_MS))


class MeshRunner:
    def __init__(self, run: ResolvedRun) -> None:
        self.run = run
        self.scn = run.scenario
        self.moon = [h for h in run.hosts if h.index >= 0]
        self.by_name = {h.name: h.index for h in self.moon}
        self.model = LinkModel(self.scn)
        spec = {h.name: h for h in self.scn.hosts}
        self.positions: list[tuple[float, float]] = [
            self.model.clamp((spec[h.name].x, spec[h.name].y)) for h in self.moon
        ]
        self.dirty = True
        self.lock = threading.Lock()
        self.status_path = run.run_dir / "ns3.status.json"
        self.state = "loading"
        self.error = ""
        self.links: list[dict[str, Any]] = []
        self.updates = 0
        self.rejected = 0
        self.cuts: set[frozenset[str]] = set()
        self.started_wall = time.time()
        self.t_run = 0.0
        self.ns: Any = None
        self.emu: Any = None

    # -- status -------------------------------------------------------------------------
    def write(self) -> None:
        emu = self.emu
        write_status(
            self.status_path,
            {
                "pid": os.getpid(),
                "state": self.state,
                "error": self.error,
                "started_at": self.started_wall,
                "run_started_at": self.t_run,
                "sim_time_s": emu.get_sim() if emu is not None else 0.0,
                "lag_s": emu.get_lag() if emu is not None else 0.0,
                "lag_max_s": emu.get_lag_max() if emu is not None else 0.0,
                "max_lag_s": self.scn.wifi.max_lag_s,
                "peer_link_open": int(emu.get_open()) if emu is not None else 0,
                "peer_link_close": int(emu.get_close()) if emu is not None else 0,
                "position_updates": self.updates,
                "position_rejected": self.rejected,
                "positions": {h.name: list(self.positions[h.index]) for h in self.moon},
                "cuts": sorted(sorted(c) for c in self.cuts),
                "links": self.links,
            },
        )

    # -- the loss matrix ------------------------------------------------------------------
    def push_losses(self) -> None:
        with self.lock:
            pos = list(self.positions)
            self.dirty = False
        pairs = self.model.losses(pos)
        names = [h.name for h in self.moon]
        links = []
        for p in pairs:
            cut = frozenset((names[p.a], names[p.b])) in self.cuts
            loss = self.scn.wifi.nlos_loss_db + 200.0 if cut else p.loss_db
            self.emu.push_loss(p.a, p.b, loss)
            links.append(
                {
                    "a": names[p.a],
                    "b": names[p.b],
                    "loss_db": round(p.loss_db, 2),
                    "rx_dbm": round(p.rx_dbm, 2) if math.isfinite(p.rx_dbm) else None,
                    "los": p.los,
                    "up": p.up and not cut,
                    "cut": cut,
                }
            )
        for i, (x, y) in enumerate(pos):
            self.emu.push_move(i, x, y)
        self.links = links

    def positions_loop(self, sock: socket.socket, stop: threading.Event) -> None:
        period = 1.0 / self.scn.wifi.update_hz
        sock.settimeout(period)
        last = 0.0
        while not stop.is_set():
            try:
                data = sock.recv(4096)
            except TimeoutError:
                pass
            else:
                if b'"cut"' in data:
                    self._override(data)
                else:
                    self._move(data)
            now = time.monotonic()
            if self.dirty and now - last >= period:
                last = now
                try:
                    self.push_losses()
                except Exception as exc:  # a DEM query failing must not kill the mesh silently
                    log.exception("loss update failed")
                    self.error = f"loss update failed: {exc}"

    def _move(self, data: bytes) -> None:
        try:
            u = PositionUpdate.model_validate_json(data)
            idx = self.by_name[u.host]
        except (ValidationError, KeyError):
            self.rejected += 1
            return
        with self.lock:
            self.positions[idx] = self.model.clamp((u.x, u.y))
            self.dirty = True
        self.updates += 1

    def _override(self, data: bytes) -> None:
        try:
            o = LinkOverride.model_validate_json(data)
            if not set(o.cut) <= set(self.by_name) or o.cut[0] == o.cut[1]:
                raise KeyError(o.cut)
        except (ValidationError, KeyError):
            self.rejected += 1
            return
        pair = frozenset(o.cut)
        with self.lock:
            if o.down:
                self.cuts.add(pair)
            else:
                self.cuts.discard(pair)
            self.dirty = True
        log.info("link %s-%s %s", *o.cut, "cut" if o.down else "restored")

    def watch_loop(self, stop: threading.Event) -> None:
        over = 0
        while not stop.wait(0.5):
            lag = self.emu.get_lag()
            over = over + 1 if lag > self.scn.wifi.max_lag_s else 0
            if over >= 4 and self.state == "running":
                # Fail loudly: a lagging emulator would report delays it did not emulate.
                self.state = "failed"
                self.error = (
                    f"real time lost: the simulation lags {lag:.3f} s "
                    f"(limit {self.scn.wifi.max_lag_s} s); fewer hosts or less traffic"
                )
                log.critical(self.error)
                self.write()
                self.emu.request_stop()
                return
            if self.state in ("starting", "running"):
                if self.state == "starting" and self.emu.get_sim() >= 0.3:
                    self.state = "running"
                self.write()

    # -- ns-3 -----------------------------------------------------------------------------
    def build(self) -> None:
        import cppyy
        from ns import ns

        self.ns = ns
        cppyy.cppdef(_CPP)
        emu = cppyy.gbl.mobemu
        self.emu = emu
        w = self.scn.wifi
        ns.GlobalValue.Bind(
            "SimulatorImplementationType", ns.StringValue("ns3::RealtimeSimulatorImpl")
        )
        ns.GlobalValue.Bind("ChecksumEnabled", ns.BooleanValue(True))
        ns.RngSeedManager.SetSeed(self.scn.seed + 1)
        # Peer links close after 2 lost beacons or 2 failed frames by default: collisions
        # under load made them flap a few times a minute with nobody moving. 10 of each (a
        # 0.5 s beacon: 5 s) still notices a link that is really gone.
        for attr in ("MaxBeaconLoss", "MaxPacketFailure"):
            ns.Config.SetDefault(
                f"ns3::dot11s::PeerLink::{attr}", ns.UintegerValue(w.peer_link_tolerance)
            )
        n = len(self.moon)
        nodes = ns.NodeContainer()
        nodes.Create(n)
        mobility = ns.MobilityHelper()
        mobility.SetMobilityModel("ns3::ConstantPositionMobilityModel")
        mobility.Install(nodes)
        for i in range(n):
            m = nodes.Get(i).GetObject[ns.MobilityModel]()
            x, y = self.positions[i]
            m.SetPosition(ns.Vector(x, y, 0.0))
            emu.add_node(m)
        loss = ns.CreateObject[ns.MatrixPropagationLossModel]()
        loss.SetDefaultLoss(w.nlos_loss_db + 200.0)
        emu.set_model(loss)
        channel = ns.CreateObject[ns.YansWifiChannel]()
        channel.SetPropagationLossModel(loss)
        channel.SetPropagationDelayModel(ns.CreateObject[ns.ConstantSpeedPropagationDelayModel]())
        phy = ns.YansWifiPhyHelper()
        phy.SetChannel(channel)
        # Same sensitivity and noise floor as the offline model (k T B at the scenario's T).
        phy.Set("RxSensitivity", ns.DoubleValue(self.scn.radio.threshold_dbm))
        # ns-3 ignores frames below -82 dBm by default (its preamble detection model): the
        # offline model's threshold decides instead.
        ns.Config.SetDefault(
            "ns3::ThresholdPreambleDetectionModel::MinimumRssi",
            ns.DoubleValue(self.scn.radio.threshold_dbm),
        )
        phy.Set(
            "RxNoiseFigure", ns.DoubleValue(10 * math.log10(self.scn.radio.temperature_k / 290))
        )
        mesh = ns.MeshHelper.Default()
        mesh.SetStackInstaller("ns3::Dot11sStack")
        mesh.SetMacType("RandomStart", ns.TimeValue(ns.Seconds(0.1)))
        mesh.SetNumberOfInterfaces(1)
        mesh.SetStandard(
            ns.WIFI_STANDARD_80211a if w.standard == "80211a" else ns.WIFI_STANDARD_80211g
        )
        mesh.SetRemoteStationManager(
            "ns3::ConstantRateWifiManager",
            "DataMode",
            ns.StringValue(w.data_mode),
            "ControlMode",
            ns.StringValue(w.control_mode),
        )
        devs = mesh.Install(phy, nodes)
        spec = {h.name: h for h in self.scn.hosts}
        for h in self.moon:
            dbm = 10 * math.log10(spec[h.name].antenna.transmit_power_w * 1000.0)
            ns.Config.Set(
                f"/NodeList/{h.index}/DeviceList/*/$ns3::WifiNetDevice/Phy/TxPowerStart",
                ns.DoubleValue(dbm),
            )
            ns.Config.Set(
                f"/NodeList/{h.index}/DeviceList/*/$ns3::WifiNetDevice/Phy/TxPowerEnd",
                ns.DoubleValue(dbm),
            )
        self.mesh_helper = mesh
        self.devs = devs
        macs = {}
        for h in self.moon:
            mac = str(ns.Mac48Address.ConvertFrom(devs.Get(h.index).GetAddress()))
            macs[h.name] = mac
            assert h.mesh_tap is not None
            netns.add_tap(h.mesh_tap, mac)
            tb = ns.TapBridgeHelper()
            tb.SetAttribute("Mode", ns.StringValue("UseLocal"))
            tb.SetAttribute("DeviceName", ns.StringValue(h.mesh_tap))
            tb.Install(nodes.Get(h.index), devs.Get(h.index))
        (self.run.run_dir / "macs.json").write_text(json.dumps(macs))
        if w.pcap:
            pdir = self.run.run_dir / "pcap"
            pdir.mkdir(exist_ok=True)
            for h in self.moon:
                emu.cap_open(
                    h.index,
                    str(pdir / f"mesh-{h.index}-1.pcap"),
                    int(macs[h.name].replace(":", ""), 16),
                )
        self.push_losses()
        emu.apply()
        emu.start()

    def reports(self) -> None:
        """HWMP/peer-link counters per host (ns-3's mesh report), for `mob mesh stats`."""
        import cppyy

        out = self.run.run_dir / "reports"
        out.mkdir(exist_ok=True)
        for h in self.moon:
            f = cppyy.gbl.std.ofstream(str(out / f"{h.name}.xml"))
            self.mesh_helper.Report(self.devs.Get(h.index), f)
            f.close()

    def main(self) -> int:
        stop = threading.Event()
        self.write()
        try:
            self.build()
        except Exception as exc:
            self.state, self.error = "failed", f"ns-3 set-up failed: {exc}"
            log.critical(self.error)
            self.write()
            return 1
        sock_path = self.run.positions_socket
        sock_path.unlink(missing_ok=True)
        sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        sock.bind(str(sock_path))
        os.chmod(sock_path, 0o666)
        threads = [
            threading.Thread(target=self.positions_loop, args=(sock, stop), daemon=True),
            threading.Thread(target=self.watch_loop, args=(stop,), daemon=True),
            threading.Thread(target=self.signal_loop, daemon=True),
        ]
        for t in threads:
            t.start()
        self.state = "starting"
        self.t_run = time.time()
        self.write()
        ns = self.ns
        ns.Simulator.Run.__release_gil__ = True  # let the Python threads run beside it
        ns.Simulator.Run()
        stop.set()
        failed = self.state == "failed"
        try:
            self.reports()
        except Exception:
            log.exception("mesh reports failed")
        self.emu.cap_close()  # flushes the captures
        ns.Simulator.Destroy()
        if not failed:
            self.state = "stopped"
        self.write()
        sock.close()
        sock_path.unlink(missing_ok=True)
        return EXIT_LAG if failed else 0

    def signal_loop(self) -> None:
        # SIGTERM/SIGINT are blocked in every thread; this one takes them and stops ns-3
        # cleanly (a Python handler would never run while the main thread is inside ns-3).
        signal.sigwait({signal.SIGTERM, signal.SIGINT})
        log.info("stopping the mesh")
        self.emu.request_stop()


def main(argv: list[str]) -> int:
    logging.basicConfig(level=logging.INFO, format="%(asctime)s ns3-mesh %(levelname)s %(message)s")
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM, signal.SIGINT})
    run = ResolvedRun.model_validate_json((Path(argv[0]) / "run.json").read_text())
    return MeshRunner(run).main()


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
