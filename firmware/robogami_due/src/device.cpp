// Device logic of the Arduino Due (paper, Fig. S5 cascaded joint PID with limits, Fig. S8;
// see device.h, docs/protocol.md).
#include "device.h"

#include <math.h>
#include <string.h>

namespace robogami {

namespace {
float clampf(float x, float lo, float hi) { return x < lo ? lo : (x > hi ? hi : x); }
bool seq_newer(uint16_t seq, uint16_t last) {  // RFC 1982 serial-number arithmetic
  uint16_t d = static_cast<uint16_t>(seq - last);
  return d != 0 && d < 0x8000;
}
}  // namespace

DeviceCore::DeviceCore(const DeviceLimits& limits, const DeviceSettings& settings, FrameSink& sink)
    : lim_(limits), set_(settings), sink_(sink), watchdog_us_(settings.watchdog_ms * 1000u) {
  for (size_t i = 0; i < MAX_MOTORS; ++i) {
    measured_[i] = measured_vel_[i] = target_vel_[i] = 0.0f;
    // Inside the limits from the start (torque is off until ENABLE re-captures anyway).
    target_[i] = i < lim_.n_motors ? lim_.theta_min[i] : 0.0f;
  }
  for (size_t c = 0; c < FAULT_CODE_COUNT; ++c) {
    pending_[c] = reported_once_[c] = false;
    last_report_us_[c] = 0;
    counts_[c] = 0;
  }
}

void DeviceCore::set_measured(const float* theta, const float* dtheta) {
  memcpy(measured_, theta, lim_.n_motors * sizeof(float));
  memcpy(measured_vel_, dtheta, lim_.n_motors * sizeof(float));
}

void DeviceCore::hold() {
  // Already holding (watchdog, stop, fault, torque off): a second reason to hold does not
  // move the target. ENABLE re-captures explicitly (capture_measured).
  if (holding_ || stopped_ || faulted_ || !enabled_) return;
  capture_measured();
}

void DeviceCore::capture_measured() {
  for (size_t i = 0; i < lim_.n_motors; ++i) {
    // clampf passes a NaN through: a non-finite reading keeps the current target, which
    // is always inside the limits, instead of handing the PID a NaN.
    if (isfinite(measured_[i])) target_[i] = clampf(measured_[i], lim_.theta_min[i], lim_.theta_max[i]);
    target_vel_[i] = 0.0f;
  }
}

void DeviceCore::send(uint8_t type, const uint8_t* payload, size_t len) {
  uint8_t wire[MAX_WIRE_FRAME];
  size_t n = encode_frame(type, seq_++, payload, len, wire, sizeof(wire));
  if (n) sink_.write(wire, n);
}

void DeviceCore::queue_fault(FaultCode code, uint8_t motor, uint16_t ref_seq, float value) {
  ++counts_[code];
  Fault& f = pending_msg_[code];
  f.count = pending_[code] ? static_cast<uint16_t>(f.count < 0xFFFF ? f.count + 1 : f.count) : 1;
  f.code = code;
  f.motor = motor;
  f.ref_seq = ref_seq;
  f.value = value;
  pending_[code] = true;
}

void DeviceCore::report(FaultCode code, uint8_t motor, float value, uint32_t now_us, bool latch) {
  (void)now_us;
  if (latch && !faulted_) {
    hold();
    faulted_ = true;
  }
  queue_fault(code, motor, 0, value);
}

void DeviceCore::on_bytes(const uint8_t* data, size_t len, uint32_t now_us) {
  Frame f;
  for (size_t i = 0; i < len; ++i) {
    StreamDecoder::Result r = decoder_.push(data[i], &f);
    if (r == StreamDecoder::ERROR) {
      queue_fault(FAULT_BAD_FRAME, NO_MOTOR, 0, static_cast<float>(decoder_.last_error()));
    } else if (r == StreamDecoder::FRAME) {
      handle(f, now_us);
    }
  }
}

void DeviceCore::handle(const Frame& f, uint32_t now_us) {
  if (f.version != PROTOCOL_VERSION) {
    queue_fault(FAULT_VERSION_MISMATCH, NO_MOTOR, f.seq, static_cast<float>(f.version));
    return;
  }
  switch (f.type) {
    case MSG_HELLO: {
      Hello h;
      if (!h.unpack(f.payload, f.len)) break;
      if (enabled_ && !stopped_) {  // a new host mid-run: stop until it enables
        hold();
        stopped_ = true;
      }
      uint16_t wd = h.watchdog_ms ? h.watchdog_ms : set_.watchdog_ms;
      wd = wd < 5 ? 5 : (wd > 50 ? 50 : wd);
      watchdog_us_ = wd * 1000u;
      session_ = true;
      imu_rate_hz_ = 0;  // a new host subscribes again
      Config c;
      c.firmware_version = set_.firmware_version;
      c.watchdog_ms = wd;
      c.state_rate_hz = set_.state_rate_hz;
      c.n_motors = lim_.n_motors;
      for (size_t i = 0; i < lim_.n_motors; ++i) {
        c.theta_min[i] = lim_.theta_min[i];
        c.theta_max[i] = lim_.theta_max[i];
        c.dtheta_max[i] = lim_.dtheta_max[i];
      }
      send_msg(MSG_CONFIG, c);
      return;
    }
    case MSG_HEARTBEAT: {
      Heartbeat h;
      if (h.unpack(f.payload, f.len)) return;
      break;
    }
    case MSG_ENABLE: {
      Enable e;
      if (!e.unpack(f.payload, f.len)) break;
      if (e.on) {
        capture_measured();  // target := measured before torque goes on, so nothing jumps
        enabled_ = true;
        stopped_ = holding_ = faulted_ = false;
        have_cmd_seq_ = false;
        last_cmd_us_ = now_us;
      } else {
        hold();
        enabled_ = false;
      }
      return;
    }
    case MSG_PROTECTIVE_STOP: {
      ProtectiveStop s;
      if (!s.unpack(f.payload, f.len)) break;
      if (!stopped_) {
        hold();
        stopped_ = true;
      }
      return;
    }
    case MSG_IMU_SUBSCRIBE: {
      ImuSubscribe s;
      if (!s.unpack(f.payload, f.len)) break;
      uint16_t r = s.rate_hz;
      imu_rate_hz_ = r == 0 ? 0 : (r < IMU_RATE_MIN_HZ ? IMU_RATE_MIN_HZ : (r > IMU_RATE_MAX_HZ ? IMU_RATE_MAX_HZ : r));
      return;
    }
    case MSG_JOINT_COMMAND: {
      JointCommand c;
      if (!c.unpack(f.payload, f.len)) break;
      command(c, f.seq, now_us);
      return;
    }
    default:
      queue_fault(FAULT_UNKNOWN_TYPE, NO_MOTOR, f.seq, static_cast<float>(f.type));
      return;
  }
  queue_fault(FAULT_BAD_PAYLOAD, NO_MOTOR, f.seq, static_cast<float>(f.len));
}

void DeviceCore::command(const JointCommand& c, uint16_t seq, uint32_t now_us) {
  if (!enabled_ || stopped_ || faulted_) {
    queue_fault(FAULT_NOT_ENABLED, NO_MOTOR, seq, 0.0f);
    return;
  }
  if (have_cmd_seq_ && !seq_newer(seq, last_cmd_seq_)) return;  // not a fresh command
  bool finite = c.n == lim_.n_motors;
  for (size_t i = 0; finite && i < c.n; ++i)
    finite = isfinite(c.theta_d[i]) && isfinite(c.dtheta_d[i]);
  if (!finite) {
    hold();
    stopped_ = true;
    queue_fault(FAULT_BAD_COMMAND, NO_MOTOR, seq, static_cast<float>(c.n));
    return;
  }
  const float tol = set_.range_tolerance;
  for (size_t i = 0; i < c.n; ++i) {
    bool bad_p = c.theta_d[i] < lim_.theta_min[i] - tol || c.theta_d[i] > lim_.theta_max[i] + tol;
    bool bad_v = fabsf(c.dtheta_d[i]) > lim_.dtheta_max[i] + tol;
    if (bad_p || bad_v) {
      hold();
      stopped_ = true;
      queue_fault(FAULT_OUT_OF_RANGE, static_cast<uint8_t>(i), seq,
                  bad_p ? c.theta_d[i] : c.dtheta_d[i]);
      return;
    }
  }
  for (size_t i = 0; i < c.n; ++i) {
    target_[i] = clampf(c.theta_d[i], lim_.theta_min[i], lim_.theta_max[i]);
    target_vel_[i] = clampf(c.dtheta_d[i], -lim_.dtheta_max[i], lim_.dtheta_max[i]);
  }
  have_cmd_seq_ = true;
  last_cmd_seq_ = seq;
  last_cmd_us_ = now_us;
  holding_ = false;
}

void DeviceCore::update(uint32_t now_us) {
  if (enabled_ && !stopped_ && !holding_ && now_us - last_cmd_us_ > watchdog_us_) {
    hold();
    holding_ = true;
    queue_fault(FAULT_WATCHDOG, NO_MOTOR, last_cmd_seq_, (now_us - last_cmd_us_) * 1e-6f);
  }
  if (!session_) {  // nobody to tell: faults before the first HELLO are counted, not queued
    for (size_t c = 0; c < FAULT_CODE_COUNT; ++c) pending_[c] = false;
    return;
  }
  for (size_t c = 0; c < FAULT_CODE_COUNT; ++c) {
    if (!pending_[c]) continue;
    if (reported_once_[c] && now_us - last_report_us_[c] < set_.fault_report_period_us) continue;
    send_msg(MSG_FAULT, pending_msg_[c]);
    pending_[c] = false;
    reported_once_[c] = true;
    last_report_us_[c] = now_us;
  }
}

uint8_t DeviceCore::flags() const {
  uint8_t f = 0;
  if (enabled_) f |= FLAG_ENABLED;
  if (holding_) f |= FLAG_HOLDING;
  if (stopped_) f |= FLAG_STOPPED;
  if (faulted_) f |= FLAG_FAULTED;
  if (session_) f |= FLAG_SESSION;
  return f;
}

void DeviceCore::send_state(uint32_t now_us) {
  if (!session_) return;
  JointState s;
  s.t_us = now_us;
  s.command_seq = have_cmd_seq_ ? last_cmd_seq_ : 0;
  s.flags = flags();
  s.n = lim_.n_motors;
  memcpy(s.theta, measured_, s.n * sizeof(float));
  memcpy(s.dtheta, measured_vel_, s.n * sizeof(float));
  send_msg(MSG_JOINT_STATE, s);
}

void DeviceCore::send_joystick(uint32_t now_us, bool connected, const float angles[3]) {
  if (!session_) return;
  Joystick j;
  j.t_us = now_us;
  j.connected = connected ? 1 : 0;
  for (int i = 0; i < 3; ++i) j.angles[i] = connected ? angles[i] : 0.0f;
  send_msg(MSG_JOYSTICK, j);
}

void DeviceCore::send_imu(uint32_t sample_us, uint8_t status, const float quat_wxyz[4],
                          const float omega[3]) {
  if (!session_ || imu_rate_hz_ == 0) return;
  MountImu m;
  m.t_us = sample_us;
  m.status = status;
  float norm2 = 0.0f;
  bool finite = true;
  for (int i = 0; i < 4; ++i) {
    m.quat_wxyz[i] = quat_wxyz[i];
    finite = finite && isfinite(quat_wxyz[i]);
    norm2 += quat_wxyz[i] * quat_wxyz[i];
  }
  for (int i = 0; i < 3; ++i) {
    m.omega[i] = omega[i];
    finite = finite && isfinite(omega[i]);
  }
  // The device does not vouch for a sample it cannot read as a rotation.
  if (status == IMU_OK && (!finite || fabsf(norm2 - 1.0f) > 0.02f)) m.status = IMU_SENSOR_ERROR;
  send_msg(MSG_MOUNT_IMU, m);
}

float CascadedPid::step(const PidGains& g, float theta_d, float dtheta_d, float theta,
                        float dtheta, float dt) {
  if (!(isfinite(theta_d) && isfinite(dtheta_d) && isfinite(theta) && isfinite(dtheta))) {
    reset();  // no output from a non-finite input (a NaN PWM would be cast to int: UB)
    return 0.0f;
  }
  float e = theta_d - theta;
  ipos_ += e * dt;
  float v_ref = clampf(dtheta_d + g.kp_pos * e + g.ki_pos * ipos_, -g.v_max, g.v_max);
  float ev = v_ref - dtheta;
  float u_unsat = g.kp_vel * ev + g.ki_vel * ivel_;
  float u = clampf(u_unsat, -g.u_max, g.u_max);
  if (u == u_unsat) ivel_ += ev * dt;  // anti-windup
  return u;
}

}  // namespace robogami
