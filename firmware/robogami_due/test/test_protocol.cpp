// Host unit tests of the Due's portable protocol core and device logic (g++).
//
//   test_protocol                      run the unit tests
//   test_protocol --golden-out FILE    write the golden frames (name hex) of golden_messages()
//   test_protocol --decode FILE        decode hex frames (one a line), print their fields
//
// tests/test_firmware_protocol.py compares both files with srlplan.backends.protocol.
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <string>
#include <vector>

#include "../src/device.h"
#include "../src/protocol.h"

using namespace robogami;

static int g_failures = 0, g_checks = 0;
#define CHECK(cond)                                                        \
  do {                                                                     \
    ++g_checks;                                                            \
    if (!(cond)) {                                                         \
      ++g_failures;                                                        \
      fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
    }                                                                      \
  } while (0)

typedef std::vector<uint8_t> Bytes;

static std::string hex(const Bytes& b) {
  static const char* d = "0123456789abcdef";
  std::string s;
  for (uint8_t x : b) {
    s += d[x >> 4];
    s += d[x & 15];
  }
  return s;
}

static Bytes unhex(const std::string& s) {
  Bytes b;
  for (size_t i = 0; i + 1 < s.size(); i += 2) b.push_back(static_cast<uint8_t>(strtoul(s.substr(i, 2).c_str(), 0, 16)));
  return b;
}

template <class M>
static Bytes wire(uint8_t type, const M& m, uint16_t seq) {
  uint8_t buf[MAX_WIRE_FRAME];
  size_t n = encode_message(type, m, seq, buf, sizeof(buf));
  return Bytes(buf, buf + n);
}

static uint32_t bits(float f) {
  uint32_t u;
  memcpy(&u, &f, 4);
  return u;
}

// ----------------------------------------------------------------- golden frames
// The same list is built in tests/test_firmware_protocol.py (dyadic values: exact in float32).
static std::vector<std::pair<std::string, Bytes>> golden_messages() {
  std::vector<std::pair<std::string, Bytes>> out;
  Hello h;
  h.watchdog_ms = 25;
  h.command_rate_hz = 200;
  out.push_back({"hello", wire(MSG_HELLO, h, 0)});
  Config c;
  c.firmware_version = 0x010000;
  c.watchdog_ms = 25;
  c.state_rate_hz = 200;
  c.n_motors = 3;
  for (int i = 0; i < 3; ++i) {
    c.theta_min[i] = 0.0625f;
    c.theta_max[i] = 1.5f;
    c.dtheta_max[i] = 4.75f;
  }
  out.push_back({"config", wire(MSG_CONFIG, c, 1)});
  Heartbeat hb;
  hb.t_us = 0xDEADBEEFu;
  out.push_back({"heartbeat", wire(MSG_HEARTBEAT, hb, 2)});
  Enable e;
  e.on = 1;
  out.push_back({"enable", wire(MSG_ENABLE, e, 3)});
  ProtectiveStop ps;
  ps.reason = 1;
  out.push_back({"protective_stop", wire(MSG_PROTECTIVE_STOP, ps, 4)});
  JointCommand jc;
  jc.n = 3;
  const float th[3] = {0.5f, 0.75f, 1.0f}, dth[3] = {-0.25f, 0.0f, 0.125f};
  for (int i = 0; i < 3; ++i) {
    jc.theta_d[i] = th[i];
    jc.dtheta_d[i] = dth[i];
  }
  out.push_back({"joint_command", wire(MSG_JOINT_COMMAND, jc, 0xFFFF)});
  JointState js;
  js.t_us = 123456789u;
  js.command_seq = 77;
  js.flags = FLAG_ENABLED | FLAG_SESSION;
  js.n = 3;
  const float sth[3] = {0.5f, 0.625f, 0.75f}, sdth[3] = {0.0f, -1.5f, 2.0f};
  for (int i = 0; i < 3; ++i) {
    js.theta[i] = sth[i];
    js.dtheta[i] = sdth[i];
  }
  out.push_back({"joint_state", wire(MSG_JOINT_STATE, js, 300)});
  Joystick j;
  j.t_us = 1000;
  j.connected = 1;
  j.angles[0] = 0.75f;
  j.angles[1] = 0.5f;
  j.angles[2] = 1.25f;
  out.push_back({"joystick", wire(MSG_JOYSTICK, j, 5)});
  Fault f;
  f.code = FAULT_OUT_OF_RANGE;
  f.motor = 2;
  f.ref_seq = 9;
  f.count = 3;
  f.value = -0.5f;
  out.push_back({"fault", wire(MSG_FAULT, f, 6)});
  JointCommand big;  // 36 motors, zeros in the payload, frame longer than one COBS block
  big.n = 36;
  for (int i = 0; i < 36; ++i) {
    big.theta_d[i] = 0.0f;
    big.dtheta_d[i] = 0.25f * i;
  }
  out.push_back({"joint_command_36", wire(MSG_JOINT_COMMAND, big, 7)});
  Config bc;
  bc.firmware_version = 0x010203;
  bc.n_motors = 36;
  for (int i = 0; i < 36; ++i) {
    bc.theta_min[i] = 0.0625f * i;
    bc.theta_max[i] = 1.5f;
    bc.dtheta_max[i] = 0.0f;
  }
  out.push_back({"config_36", wire(MSG_CONFIG, bc, 8)});
  ImuSubscribe sub;
  sub.rate_hz = 100;
  out.push_back({"imu_subscribe", wire(MSG_IMU_SUBSCRIBE, sub, 9)});
  MountImu imu;  // the chest mount: base z forward (R_world_base = rot_y(90 deg))
  imu.t_us = 4000000u;
  imu.status = IMU_OK;
  const float q[4] = {0.70710677f, 0.0f, 0.70710677f, 0.0f}, w[3] = {0.25f, -0.5f, 0.0f};
  for (int i = 0; i < 4; ++i) imu.quat_wxyz[i] = q[i];
  for (int i = 0; i < 3; ++i) imu.omega[i] = w[i];
  out.push_back({"mount_imu", wire(MSG_MOUNT_IMU, imu, 10)});
  return out;
}

// Canonical text of a decoded frame: the Python test prints the same for its messages.
static std::string describe(const Bytes& w) {
  char line[8192];
  if (w.empty() || w.back() != 0) return "ERROR no-delimiter";
  uint8_t raw[MAX_RAW_FRAME];
  Frame f;
  DecodeError err = decode_frame(w.data(), w.size() - 1, raw, sizeof(raw), &f);
  if (err != DecodeError::None) {
    snprintf(line, sizeof(line), "ERROR %d", static_cast<int>(err));
    return line;
  }
  std::string s;
  snprintf(line, sizeof(line), "v=%u type=%u seq=%u", f.version, f.type, f.seq);
  s = line;
  auto floats = [&](const char* name, const float* v, size_t n) {
    s += " ";
    s += name;
    s += "=";
    for (size_t i = 0; i < n; ++i) {
      snprintf(line, sizeof(line), "%s%08x", i ? "," : "", bits(v[i]));
      s += line;
    }
  };
  bool ok = true;
  Bytes re;
  switch (f.type) {
    case MSG_HELLO: {
      Hello m;
      ok = m.unpack(f.payload, f.len);
      snprintf(line, sizeof(line), " protocol_version=%u watchdog_ms=%u command_rate_hz=%u",
               m.protocol_version, m.watchdog_ms, m.command_rate_hz);
      s += line;
      re = wire(f.type, m, f.seq);
      break;
    }
    case MSG_CONFIG: {
      Config m;
      ok = m.unpack(f.payload, f.len);
      snprintf(line, sizeof(line), " protocol_version=%u firmware_version=%u watchdog_ms=%u state_rate_hz=%u n=%u",
               m.protocol_version, m.firmware_version, m.watchdog_ms, m.state_rate_hz, m.n_motors);
      s += line;
      floats("theta_min", m.theta_min, m.n_motors);
      floats("theta_max", m.theta_max, m.n_motors);
      floats("dtheta_max", m.dtheta_max, m.n_motors);
      re = wire(f.type, m, f.seq);
      break;
    }
    case MSG_HEARTBEAT: {
      Heartbeat m;
      ok = m.unpack(f.payload, f.len);
      snprintf(line, sizeof(line), " t_us=%u", m.t_us);
      s += line;
      re = wire(f.type, m, f.seq);
      break;
    }
    case MSG_ENABLE: {
      Enable m;
      ok = m.unpack(f.payload, f.len);
      snprintf(line, sizeof(line), " on=%u", m.on);
      s += line;
      re = wire(f.type, m, f.seq);
      break;
    }
    case MSG_PROTECTIVE_STOP: {
      ProtectiveStop m;
      ok = m.unpack(f.payload, f.len);
      snprintf(line, sizeof(line), " reason=%u", m.reason);
      s += line;
      re = wire(f.type, m, f.seq);
      break;
    }
    case MSG_JOINT_COMMAND: {
      JointCommand m;
      ok = m.unpack(f.payload, f.len);
      snprintf(line, sizeof(line), " n=%u", m.n);
      s += line;
      floats("theta_d", m.theta_d, m.n);
      floats("dtheta_d", m.dtheta_d, m.n);
      re = wire(f.type, m, f.seq);
      break;
    }
    case MSG_JOINT_STATE: {
      JointState m;
      ok = m.unpack(f.payload, f.len);
      snprintf(line, sizeof(line), " t_us=%u command_seq=%u flags=%u n=%u", m.t_us, m.command_seq,
               m.flags, m.n);
      s += line;
      floats("theta", m.theta, m.n);
      floats("dtheta", m.dtheta, m.n);
      re = wire(f.type, m, f.seq);
      break;
    }
    case MSG_JOYSTICK: {
      Joystick m;
      ok = m.unpack(f.payload, f.len);
      snprintf(line, sizeof(line), " t_us=%u connected=%u", m.t_us, m.connected);
      s += line;
      floats("angles", m.angles, 3);
      re = wire(f.type, m, f.seq);
      break;
    }
    case MSG_FAULT: {
      Fault m;
      ok = m.unpack(f.payload, f.len);
      snprintf(line, sizeof(line), " code=%u motor=%u ref_seq=%u count=%u", m.code, m.motor,
               m.ref_seq, m.count);
      s += line;
      floats("value", &m.value, 1);
      re = wire(f.type, m, f.seq);
      break;
    }
    case MSG_IMU_SUBSCRIBE: {
      ImuSubscribe m;
      ok = m.unpack(f.payload, f.len);
      snprintf(line, sizeof(line), " rate_hz=%u", m.rate_hz);
      s += line;
      re = wire(f.type, m, f.seq);
      break;
    }
    case MSG_MOUNT_IMU: {
      MountImu m;
      ok = m.unpack(f.payload, f.len);
      snprintf(line, sizeof(line), " t_us=%u status=%u", m.t_us, m.status);
      s += line;
      floats("quat_wxyz", m.quat_wxyz, 4);
      floats("omega", m.omega, 3);
      re = wire(f.type, m, f.seq);
      break;
    }
    default:
      return s + " ERROR unknown-type";
  }
  if (!ok) return s + " ERROR payload";
  return s + " reencoded=" + hex(re);
}

// ----------------------------------------------------------------- unit tests
static void test_crc_and_cobs() {
  const char* check = "123456789";
  CHECK(crc16(reinterpret_cast<const uint8_t*>(check), 9) == 0x29B1);
  const uint8_t v1[] = {0x11, 0x22, 0x00, 0x33};
  uint8_t out[800];
  size_t n = cobs_encode(v1, 4, out);
  const uint8_t e1[] = {0x03, 0x11, 0x22, 0x02, 0x33};
  CHECK(n == 5 && memcmp(out, e1, 5) == 0);
  uint8_t run[254];
  for (int i = 0; i < 254; ++i) run[i] = static_cast<uint8_t>(i + 1);
  n = cobs_encode(run, 254, out);
  CHECK(n == 256 && out[0] == 0xFF && out[255] == 0x01);
  // Round trips of pseudo-random data with zeros, across block boundaries.
  uint32_t x = 12345;
  for (size_t len = 0; len < 700; len += 7) {
    uint8_t data[700], back[700];
    for (size_t i = 0; i < len; ++i) {
      x = x * 1103515245u + 12345u;
      data[i] = (x >> 16) % 5 == 0 ? 0 : static_cast<uint8_t>(x >> 24);
    }
    n = cobs_encode(data, len, out);
    bool nozero = true;
    for (size_t i = 0; i < n; ++i) nozero = nozero && out[i] != 0;
    size_t m = 0;
    CHECK(nozero);
    CHECK(cobs_decode(out, n, back, sizeof(back), &m) && m == len && memcmp(back, data, len) == 0);
  }
  const uint8_t bad[] = {0x05, 0x11, 0x22};
  size_t m;
  CHECK(!cobs_decode(bad, 3, out, sizeof(out), &m));
}

static void test_stream_resync() {
  StreamDecoder d;
  Bytes stream;
  for (uint16_t s = 0; s < 20; ++s) {
    Heartbeat hb;
    hb.t_us = s * 1000u;
    Bytes w = wire(MSG_HEARTBEAT, hb, s);
    if (s % 4 == 1) w[2] ^= 0x40;                       // flipped bit
    if (s % 4 == 2) w.erase(w.begin() + 3);              // dropped byte
    if (s % 4 == 3) w.insert(w.begin() + 1, 0x5A);       // garbage byte
    stream.insert(stream.end(), w.begin(), w.end());
  }
  for (int i = 0; i < 2000; ++i) stream.insert(stream.begin() + 40, 0x7E);  // a long garbage run
  std::vector<uint16_t> got;
  Frame f;
  for (uint8_t b : stream)
    if (d.push(b, &f) == StreamDecoder::FRAME) got.push_back(f.seq);
  // Only undamaged frames (seq % 4 == 0) decode; the garbage run costs the frame it lands in.
  size_t kept = 0;
  for (uint16_t s : got) {
    CHECK(s % 4 == 0);
    ++kept;
  }
  CHECK(kept >= 4);
  CHECK(d.errors() >= 15);
}

struct BufferSink : FrameSink {
  Bytes data;
  void write(const uint8_t* p, size_t n) override { data.insert(data.end(), p, p + n); }
  std::vector<uint8_t> types() {
    std::vector<uint8_t> t;
    StreamDecoder d;
    Frame f;
    for (uint8_t b : data)
      if (d.push(b, &f) == StreamDecoder::FRAME) t.push_back(f.type);
    return t;
  }
  bool has_fault(uint8_t code) {
    StreamDecoder d;
    Frame f;
    for (uint8_t b : data) {
      if (d.push(b, &f) == StreamDecoder::FRAME && f.type == MSG_FAULT) {
        Fault m;
        if (m.unpack(f.payload, f.len) && m.code == code) return true;
      }
    }
    return false;
  }
};

static DeviceLimits limits3() {
  DeviceLimits l;
  l.n_motors = 3;
  for (int i = 0; i < 3; ++i) {
    l.theta_min[i] = 0.0873f;
    l.theta_max[i] = 1.4835f;
    l.dtheta_max[i] = 4.8f;
  }
  return l;
}

template <class M>
static void feed(DeviceCore& dev, uint8_t type, const M& m, uint16_t seq, uint32_t now) {
  Bytes w = wire(type, m, seq);
  dev.on_bytes(w.data(), w.size(), now);
}

static JointCommand cmd3(float a, float b, float c) {
  JointCommand jc;
  jc.n = 3;
  jc.theta_d[0] = a;
  jc.theta_d[1] = b;
  jc.theta_d[2] = c;
  for (int i = 0; i < 3; ++i) jc.dtheta_d[i] = 0.0f;
  return jc;
}

static void test_device_watchdog_and_limits() {
  BufferSink sink;
  DeviceSettings set;
  DeviceCore dev(limits3(), set, sink);
  const float meas[3] = {0.8f, 0.8f, 0.8f}, zero[3] = {0, 0, 0};
  dev.set_measured(meas, zero);
  Hello h;
  h.watchdog_ms = 25;
  feed(dev, MSG_HELLO, h, 0, 0);
  CHECK(dev.session());
  CHECK(!sink.types().empty() && sink.types()[0] == MSG_CONFIG);
  // A command before ENABLE is ignored and reported.
  feed(dev, MSG_JOINT_COMMAND, cmd3(1.0f, 1.0f, 1.0f), 1, 1000);
  dev.update(1000);
  CHECK(sink.has_fault(FAULT_NOT_ENABLED));
  CHECK(fabsf(dev.target()[0] - 1.0f) > 0.1f);  // not applied
  Enable e;
  feed(dev, MSG_ENABLE, e, 2, 2000);
  CHECK(dev.enabled() && fabsf(dev.target()[1] - 0.8f) < 1e-6f);  // target := measured
  feed(dev, MSG_JOINT_COMMAND, cmd3(1.0f, 0.9f, 0.7f), 3, 5000);
  CHECK(fabsf(dev.target()[0] - 1.0f) < 1e-6f);
  // Commands every 5 ms keep it tracking; a 25 ms gap trips the watchdog.
  for (uint32_t t = 10000; t <= 30000; t += 5000) {
    feed(dev, MSG_JOINT_COMMAND, cmd3(1.0f, 0.9f, 0.7f), static_cast<uint16_t>(3 + t / 5000), t);
    dev.update(t);
  }
  CHECK(!dev.holding());
  dev.update(30000 + 25000);
  CHECK(!dev.holding());
  dev.update(30000 + 25001);
  CHECK(dev.holding());
  CHECK(fabsf(dev.target()[0] - 0.8f) < 1e-6f);  // hold = measured position
  CHECK(sink.has_fault(FAULT_WATCHDOG));
  // A second reason to hold (here a protective stop) does not move the held target.
  {
    BufferSink s2;
    DeviceCore d2(limits3(), set, s2);
    d2.set_measured(meas, zero);
    feed(d2, MSG_HELLO, h, 0, 0);
    feed(d2, MSG_ENABLE, Enable(), 1, 0);
    d2.update(30000);
    CHECK(d2.holding());
    const float moved[3] = {0.9f, 0.9f, 0.9f};
    d2.set_measured(moved, zero);
    feed(d2, MSG_PROTECTIVE_STOP, ProtectiveStop(), 2, 31000);
    CHECK(d2.stopped() && fabsf(d2.target()[0] - 0.8f) < 1e-6f);
    feed(d2, MSG_ENABLE, Enable(), 3, 32000);  // ENABLE re-captures the measured position
    CHECK(!d2.stopped() && fabsf(d2.target()[0] - 0.9f) < 1e-6f);
  }
  // A fresh command resumes; a repeated sequence number is not fresh.
  feed(dev, MSG_JOINT_COMMAND, cmd3(1.1f, 0.9f, 0.7f), 20, 60000);
  CHECK(!dev.holding() && fabsf(dev.target()[0] - 1.1f) < 1e-6f);
  feed(dev, MSG_JOINT_COMMAND, cmd3(1.2f, 0.9f, 0.7f), 20, 61000);
  CHECK(fabsf(dev.target()[0] - 1.1f) < 1e-6f);
  // Within the tolerance: clamped. Beyond: rejected, hold, stop latched, FAULT.
  feed(dev, MSG_JOINT_COMMAND, cmd3(1.4835f + 5e-4f, 0.9f, 0.7f), 21, 62000);
  CHECK(!dev.stopped() && dev.target()[0] <= 1.4835f);
  feed(dev, MSG_JOINT_COMMAND, cmd3(1.0f, 2.0f, 0.7f), 22, 63000);
  dev.update(63000 + 60000);
  CHECK(dev.stopped() && sink.has_fault(FAULT_OUT_OF_RANGE));
  for (int i = 0; i < 3; ++i) CHECK(dev.target()[i] >= 0.0873f && dev.target()[i] <= 1.4835f);
  feed(dev, MSG_JOINT_COMMAND, cmd3(1.0f, 1.0f, 0.7f), 23, 130000);
  CHECK(fabsf(dev.target()[1] - 0.8f) < 1e-6f);  // still stopped: ignored
  // NaN is rejected too, after a re-enable.
  feed(dev, MSG_ENABLE, e, 24, 140000);
  CHECK(!dev.stopped());
  feed(dev, MSG_JOINT_COMMAND, cmd3(NAN, 1.0f, 0.7f), 25, 141000);
  CHECK(dev.stopped());
  // A protective stop latches; ENABLE clears it.
  feed(dev, MSG_ENABLE, e, 26, 150000);
  ProtectiveStop ps;
  feed(dev, MSG_PROTECTIVE_STOP, ps, 27, 151000);
  CHECK(dev.stopped() && (dev.flags() & FLAG_STOPPED));
  // Garbage is reported as BAD_FRAME, rate-limited: many errors, few FAULT frames.
  size_t before = sink.data.size();
  uint8_t junk[64];
  for (int k = 0; k < 64; ++k) junk[k] = static_cast<uint8_t>(k % 3 == 0 ? 0 : 0xA5);
  for (uint32_t t = 200000; t < 210000; t += 1000) {
    dev.on_bytes(junk, sizeof(junk), t);
    dev.update(t);
  }
  CHECK(dev.fault_count(FAULT_BAD_FRAME) > 100);
  CHECK(sink.data.size() - before < 4 * 20);  // at most a FAULT frame or so per 50 ms
}

static void test_device_imu_subscription() {
  // MOUNT_IMU goes out only while a host subscribes; the rate is clamped to 100-200 Hz; a
  // new HELLO ends the subscription; a sample that is no rotation is never sent as OK.
  BufferSink sink;
  DeviceSettings set;
  DeviceCore dev(limits3(), set, sink);
  const float q[4] = {1, 0, 0, 0}, w[3] = {0, 0, 0};
  auto imu_frames = [&](MountImu* last) {
    StreamDecoder d;
    Frame f;
    int n = 0;
    for (uint8_t b : sink.data) {
      if (d.push(b, &f) == StreamDecoder::FRAME && f.type == MSG_MOUNT_IMU) {
        ++n;
        if (last) CHECK(last->unpack(f.payload, f.len));
      }
    }
    return n;
  };
  dev.send_imu(0, IMU_OK, q, w);  // no session
  Hello h;
  feed(dev, MSG_HELLO, h, 0, 0);
  dev.send_imu(1000, IMU_OK, q, w);  // no subscription
  CHECK(imu_frames(nullptr) == 0 && dev.imu_rate_hz() == 0);
  ImuSubscribe sub;
  sub.rate_hz = 50;
  feed(dev, MSG_IMU_SUBSCRIBE, sub, 1, 2000);
  CHECK(dev.imu_rate_hz() == IMU_RATE_MIN_HZ);
  sub.rate_hz = 1000;
  feed(dev, MSG_IMU_SUBSCRIBE, sub, 2, 3000);
  CHECK(dev.imu_rate_hz() == IMU_RATE_MAX_HZ);
  MountImu m;
  dev.send_imu(4000, IMU_OK, q, w);
  CHECK(imu_frames(&m) == 1 && m.status == IMU_OK && m.t_us == 4000 && m.quat_wxyz[0] == 1.0f);
  const float bad[4] = {0.9f, 0, 0, 0}, nan[4] = {NAN, 0, 0, 0};
  dev.send_imu(5000, IMU_OK, bad, w);
  CHECK(imu_frames(&m) == 2 && m.status == IMU_SENSOR_ERROR);
  dev.send_imu(6000, IMU_OK, nan, w);
  CHECK(imu_frames(&m) == 3 && m.status == IMU_SENSOR_ERROR);
  dev.send_imu(7000, IMU_CALIBRATING, q, w);
  CHECK(imu_frames(&m) == 4 && m.status == IMU_CALIBRATING);
  // A bad payload length is BAD_PAYLOAD, the subscription unchanged.
  uint8_t three[3] = {1, 2, 3};
  uint8_t buf[MAX_WIRE_FRAME];
  size_t n = encode_frame(MSG_IMU_SUBSCRIBE, 3, three, 3, buf, sizeof(buf));
  dev.on_bytes(buf, n, 8000);
  dev.update(8000);
  CHECK(sink.has_fault(FAULT_BAD_PAYLOAD) && dev.imu_rate_hz() == IMU_RATE_MAX_HZ);
  feed(dev, MSG_HELLO, h, 4, 9000);
  CHECK(dev.imu_rate_hz() == 0);
  sub.rate_hz = 0;
  feed(dev, MSG_IMU_SUBSCRIBE, sub, 5, 10000);
  CHECK(dev.imu_rate_hz() == 0);
}

static void test_device_fuzz_never_leaves_limits() {
  // Random bytes interleaved with valid frames of every type, commands drawn partly out of
  // range and non-finite: the device never crashes and its targets stay inside the limits.
  BufferSink sink;
  DeviceSettings set;
  DeviceLimits lim = limits3();
  DeviceCore dev(lim, set, sink);
  uint32_t x = 987654321u;
  auto rnd = [&x]() { x ^= x << 13; x ^= x >> 17; x ^= x << 5; return x; };
  auto frand = [&](float lo, float hi) { return lo + (hi - lo) * (rnd() % 100000) / 100000.0f; };
  const float zero[3] = {0, 0, 0};
  uint16_t seq = 0;
  uint32_t now = 0;
  size_t applied = 0;
  for (int k = 0; k < 20000; ++k) {
    now += 1000 + rnd() % 4000;
    float meas[3] = {frand(0.0873f, 1.4835f), frand(0.0873f, 1.4835f), frand(0.0873f, 1.4835f)};
    dev.set_measured(meas, zero);
    uint32_t r = rnd() % 10;
    if (r < 2) {
      uint8_t junk[40];
      for (auto& b : junk) b = static_cast<uint8_t>(rnd() % 4 == 0 ? 0 : rnd());
      dev.on_bytes(junk, sizeof(junk), now);
    } else if (r == 2) {
      feed(dev, MSG_ENABLE, Enable(), seq++, now);
    } else if (r == 3) {
      Hello h;
      feed(dev, MSG_HELLO, h, seq++, now);
    } else if (r == 4 && rnd() % 4 == 0) {
      feed(dev, MSG_PROTECTIVE_STOP, ProtectiveStop(), seq++, now);
    } else {
      JointCommand c = cmd3(frand(-0.5f, 2.0f), frand(0.0f, 1.6f), frand(0.08f, 1.49f));
      if (rnd() % 50 == 0) c.theta_d[rnd() % 3] = NAN;
      if (rnd() % 20 == 0) c.n = 2;
      uint16_t s = (rnd() % 10 == 0) ? static_cast<uint16_t>(seq - 3) : seq++;
      feed(dev, MSG_JOINT_COMMAND, c, s, now);
      bool in = c.n == 3;
      for (int i = 0; in && i < 3; ++i)
        in = c.theta_d[i] >= lim.theta_min[i] && c.theta_d[i] <= lim.theta_max[i];
      if (in && dev.enabled() && !dev.stopped() && fabsf(dev.target()[0] - c.theta_d[0]) < 1e-7f) ++applied;
    }
    dev.update(now);
    for (int i = 0; i < 3; ++i) {
      CHECK(isfinite(dev.target()[i]));
      CHECK(dev.target()[i] >= lim.theta_min[i] && dev.target()[i] <= lim.theta_max[i]);
      CHECK(fabsf(dev.target_velocity()[i]) <= lim.dtheta_max[i]);
    }
  }
  CHECK(applied > 100);  // valid commands did get through between the faults
}

static void test_non_finite_measurement_never_reaches_the_target_or_the_pwm() {
  BufferSink sink;
  DeviceSettings set;
  DeviceCore dev(limits3(), set, sink);
  const float meas[3] = {0.8f, 0.8f, 0.8f}, zero[3] = {0, 0, 0};
  dev.set_measured(meas, zero);
  Hello h;
  feed(dev, MSG_HELLO, h, 0, 0);
  Enable e;
  feed(dev, MSG_ENABLE, e, 1, 1000);
  const float bad[3] = {0.7f, NAN, INFINITY};
  dev.set_measured(bad, zero);
  ProtectiveStop s;
  feed(dev, MSG_PROTECTIVE_STOP, s, 2, 2000);  // hold: target := measured where finite
  CHECK(dev.stopped() && fabsf(dev.target()[0] - 0.7f) < 1e-6f);
  for (int i = 0; i < 3; ++i) CHECK(isfinite(dev.target()[i]) && isfinite(dev.target_velocity()[i]));
  CHECK(fabsf(dev.target()[1] - 0.8f) < 1e-6f && fabsf(dev.target()[2] - 0.8f) < 1e-6f);
  feed(dev, MSG_ENABLE, e, 3, 3000);  // ENABLE re-captures, still never a NaN target
  for (int i = 0; i < 3; ++i) CHECK(isfinite(dev.target()[i]));
  PidGains g;
  CascadedPid pid;
  CHECK(pid.step(g, 1.0f, 0.0f, NAN, 0.0f, 2.5e-3f) == 0.0f);
  CHECK(pid.step(g, 1.0f, 0.0f, 0.9f, INFINITY, 2.5e-3f) == 0.0f);
  float u = pid.step(g, 1.0f, 0.0f, 0.9f, 0.0f, 2.5e-3f);
  CHECK(isfinite(u) && u > 0.0f);  // the integrators were not poisoned
}

static void test_pid_converges() {
  // A rotor J with viscous friction driven by u [N m]: the cascade brings it to theta_d.
  PidGains g;
  g.u_max = 1.4f;
  CascadedPid pid;
  float theta = 0.3f, w = 0.0f;
  const float J = 2e-3f, b = 0.01f, dt = 2.5e-4f;
  for (int k = 0; k < 8000; ++k) {  // 2 s
    float u = pid.step(g, 1.2f, 0.0f, theta, w, dt);
    w += (u - b * w) / J * dt;
    theta += w * dt;
  }
  CHECK(fabsf(theta - 1.2f) < 2e-3f);
  CHECK(fabsf(w) < 1e-2f);
}

// --replay FILE: lines "<t_us> tick" or "<t_us> <hex bytes>" drive a DeviceCore of 6 motors
// (3 strong + 3 lightweight: 5-85 deg, 4.8 / 6.0 rad/s) measuring 0.8 rad everywhere; after
// each line print the flags, targets and the FAULT frames it sent. The Python emulator
// replays the same file in tests/test_firmware_protocol.py: the two must agree.
static int replay(const char* path) {
  FILE* f = fopen(path, "r");
  if (!f) return 2;
  DeviceLimits lim;
  lim.n_motors = 6;
  for (int i = 0; i < 6; ++i) {
    lim.theta_min[i] = static_cast<float>(5.0 * M_PI / 180.0);
    lim.theta_max[i] = static_cast<float>(85.0 * M_PI / 180.0);
    lim.dtheta_max[i] = i < 3 ? 4.8f : 6.0f;
  }
  BufferSink sink;
  DeviceSettings set;
  DeviceCore dev(lim, set, sink);
  const float meas[6] = {0.8f, 0.8f, 0.8f, 0.8f, 0.8f, 0.8f}, zero[6] = {0, 0, 0, 0, 0, 0};
  StreamDecoder out;
  char buf[8192];
  while (fgets(buf, sizeof(buf), f)) {
    unsigned long t_us = 0;
    char what[8000];
    if (sscanf(buf, "%lu %7999s", &t_us, what) != 2) continue;
    uint32_t now = static_cast<uint32_t>(t_us);
    dev.set_measured(meas, zero);
    if (strcmp(what, "tick") != 0) {
      Bytes b = unhex(what);
      dev.on_bytes(b.data(), b.size(), now);
    }
    dev.update(now);
    printf("flags=%u target=", dev.flags());
    for (int i = 0; i < 6; ++i) printf("%s%.7g", i ? "," : "", dev.target()[i]);
    printf(" vel=");
    for (int i = 0; i < 6; ++i) printf("%s%.7g", i ? "," : "", dev.target_velocity()[i]);
    printf(" imu_hz=%u faults=", dev.imu_rate_hz());
    Frame fr;
    bool first = true;
    for (uint8_t byte : sink.data) {
      if (out.push(byte, &fr) != StreamDecoder::FRAME || fr.type != MSG_FAULT) continue;
      Fault m;
      if (!m.unpack(fr.payload, fr.len)) continue;
      printf("%s%u:%u:%u", first ? "" : ";", m.code, m.count, m.motor);
      first = false;
    }
    sink.data.clear();
    printf("\n");
  }
  fclose(f);
  return 0;
}

int main(int argc, char** argv) {
  if (argc == 3 && strcmp(argv[1], "--replay") == 0) return replay(argv[2]);
  if (argc == 3 && strcmp(argv[1], "--golden-out") == 0) {
    FILE* f = fopen(argv[2], "w");
    if (!f) return 2;
    for (auto& kv : golden_messages()) fprintf(f, "%s %s\n", kv.first.c_str(), hex(kv.second).c_str());
    fclose(f);
    return 0;
  }
  if (argc == 3 && strcmp(argv[1], "--decode") == 0) {
    FILE* f = fopen(argv[2], "r");
    if (!f) return 2;
    char buf[8192];
    while (fgets(buf, sizeof(buf), f)) {
      std::string line(buf);
      while (!line.empty() && (line.back() == '\n' || line.back() == '\r')) line.pop_back();
      if (line.empty()) continue;
      printf("%s\n", describe(unhex(line)).c_str());
    }
    fclose(f);
    return 0;
  }
  test_crc_and_cobs();
  test_stream_resync();
  test_device_watchdog_and_limits();
  test_device_fuzz_never_leaves_limits();
  test_device_imu_subscription();
  test_pid_converges();
  test_non_finite_measurement_never_reaches_the_target_or_the_pwm();
  // Golden frames decode back to themselves.
  for (auto& kv : golden_messages()) {
    std::string d = describe(kv.second);
    CHECK(d.find("ERROR") == std::string::npos);
    CHECK(d.find("reencoded=" + hex(kv.second)) != std::string::npos);
  }
  printf("%d checks, %d failures\n", g_checks, g_failures);
  return g_failures ? 1 : 0;
}
