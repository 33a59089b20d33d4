// Device logic of the Arduino Due (portable C++): session, watchdog, limits,
// protective stop, rate-limited fault reports, and the cascaded joint PID of
// Fig. S5. The Python twin is srlplan/backends/emulator.py (DeviceEmulator).
#ifndef ROBOGAMI_DEVICE_H
#define ROBOGAMI_DEVICE_H

#include <stddef.h>
#include <stdint.h>

#include "protocol.h"

namespace robogami {

// Where the device's outgoing frames go (SerialUSB on the Due, a buffer in tests).
class FrameSink {
 public:
  virtual ~FrameSink() {}
  virtual void write(const uint8_t* data, size_t len) = 0;
};

struct DeviceLimits {
  uint8_t n_motors = 0;
  float theta_min[MAX_MOTORS];   // rad
  float theta_max[MAX_MOTORS];   // rad
  float dtheta_max[MAX_MOTORS];  // rad/s
};

struct DeviceSettings {
  uint16_t watchdog_ms = 25;          // default command deadline (HELLO may ask 5-50 ms)
  uint16_t state_rate_hz = 200;
  float range_tolerance = 1e-3f;      // clamp within, reject beyond [rad, rad/s]
  uint32_t fault_report_period_us = 50000;
  uint32_t firmware_version = (1u << 16) | (1u << 8);  // 1.1.0 (MOUNT_IMU)
};

class DeviceCore {
 public:
  DeviceCore(const DeviceLimits& limits, const DeviceSettings& settings, FrameSink& sink);

  // Latest encoder reading; call every loop before the others.
  void set_measured(const float* theta, const float* dtheta);
  // Bytes from the PC.
  void on_bytes(const uint8_t* data, size_t len, uint32_t now_us);
  // Watchdog and queued fault reports; call every loop.
  void update(uint32_t now_us);
  void send_state(uint32_t now_us);
  void send_joystick(uint32_t now_us, bool connected, const float angles[3]);
  // The mount IMU's sample (sent only while a host subscribes: imu_rate_hz() > 0; the
  // board glue calls it every 1 / imu_rate_hz()). A sample with a non-finite or
  // non-unit quaternion goes out as IMU_SENSOR_ERROR, never as IMU_OK.
  void send_imu(uint32_t sample_us, uint8_t status, const float quat_wxyz[4], const float omega[3]);
  uint16_t imu_rate_hz() const { return imu_rate_hz_; }
  // A fault found on the device (servo error, TTL timeout): report, and for servo
  // faults latch FAULTED and hold.
  void report(FaultCode code, uint8_t motor, float value, uint32_t now_us, bool latch);

  const float* target() const { return target_; }
  const float* target_velocity() const { return target_vel_; }
  bool enabled() const { return enabled_; }
  bool holding() const { return holding_; }
  bool stopped() const { return stopped_; }
  bool session() const { return session_; }
  uint8_t flags() const;
  uint32_t watchdog_us() const { return watchdog_us_; }
  uint32_t fault_count(FaultCode code) const { return code < FAULT_CODE_COUNT ? counts_[code] : 0; }
  bool tracking_enabled() const { return enabled_ && !faulted_; }

 private:
  void handle(const Frame& f, uint32_t now_us);
  void command(const JointCommand& c, uint16_t seq, uint32_t now_us);
  void hold();
  void capture_measured();
  void send(uint8_t type, const uint8_t* payload, size_t len);
  template <class M>
  void send_msg(uint8_t type, const M& m) {
    uint8_t p[MAX_PAYLOAD];
    send(type, p, m.pack(p));
  }
  void queue_fault(FaultCode code, uint8_t motor, uint16_t ref_seq, float value);

  DeviceLimits lim_;
  DeviceSettings set_;
  FrameSink& sink_;
  StreamDecoder decoder_;
  float measured_[MAX_MOTORS];
  float measured_vel_[MAX_MOTORS];
  float target_[MAX_MOTORS];
  float target_vel_[MAX_MOTORS];
  bool session_ = false, enabled_ = false, stopped_ = false, holding_ = false, faulted_ = false;
  bool have_cmd_seq_ = false;
  uint16_t last_cmd_seq_ = 0;
  uint32_t last_cmd_us_ = 0;
  uint32_t watchdog_us_;
  uint16_t seq_ = 0;
  uint16_t imu_rate_hz_ = 0;  // MOUNT_IMU subscription (0: none); a HELLO ends it
  // Rate-limited fault reports: one pending report per code.
  bool pending_[FAULT_CODE_COUNT];
  Fault pending_msg_[FAULT_CODE_COUNT];
  uint32_t last_report_us_[FAULT_CODE_COUNT];
  bool reported_once_[FAULT_CODE_COUNT];
  uint32_t counts_[FAULT_CODE_COUNT];
};

// Cascaded joint controller of Fig. S5 (the same law as JointServoModel):
//   v_ref = dtheta_d + kp_pos e + ki_pos int(e),  e = theta_d - theta, |v_ref| <= v_max
//   u     = kp_vel (v_ref - dtheta) + ki_vel int(v_ref - dtheta),      |u| <= u_max
// with the velocity integrator frozen while u saturates (anti-windup).
struct PidGains {
  float kp_pos = 25.0f, ki_pos = 0.0f, kp_vel = 0.12f, ki_vel = 1.5f;
  float v_max = 4.8f, u_max = 1.0f;
};

class CascadedPid {
 public:
  void reset() { ipos_ = ivel_ = 0.0f; }
  float step(const PidGains& g, float theta_d, float dtheta_d, float theta, float dtheta, float dt);

 private:
  float ipos_ = 0.0f, ivel_ = 0.0f;
};

}  // namespace robogami

#endif  // ROBOGAMI_DEVICE_H
