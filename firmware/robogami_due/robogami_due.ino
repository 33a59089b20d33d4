// Robogami Third Arm - Arduino Due firmware (paper, Fig. S5, S8, S9; docs/protocol.md).
//
//   PC (QP, 200 Hz) --USB serial (SerialUSB, native port)--> Due --TTL (Dynamixel Shield,
//   Protocol 2.0, 1 Mbps)--> servos 1..3n;   ESP32 (BLE joystick) --Serial2--> Due
//
// The Due runs the cascaded joint PID (position -> velocity -> PWM) at 400 Hz, applies
// the joint limits, and runs the watchdog: no fresh JOINT_COMMAND within the deadline
// (25 ms) -> hold the measured position. A PROTECTIVE_STOP from the PC holds the arm with
// power on (IEC 60204-1 stop category 2). The EMERGENCY STOP is NOT in this firmware: it
// must cut the 12 V servo supply in hardware (category 0, or category 1 through a
// controlled stop and then a contactor), independent of the Due and of the USB link.
//
// The protocol and device logic live in src/ (portable C++, unit-tested on the PC with
// `make test`); this file is only the board glue. Libraries: Dynamixel2Arduino (ROBOTIS),
// Wire (the core's I2C master) for the mount IMU.
//
// Mount IMU (MOUNT_IMU, firmware 1.1): a BNO055 on the arm's base plate, I2C address 0x28,
// in its NDOF fusion mode; sent only while the PC subscribes (IMU_SUBSCRIBE). Its world
// frame is gravity-aligned (z up); its yaw is the sensor's own (magnetic north in NDOF), so
// only the vertical is a shared reference (what the keep-orientation task uses). Per arm:
// IMU_TO_BASE, the sensor's orientation on the plate (q_imu_base).

#include <Dynamixel2Arduino.h>
#include <Wire.h>

#include "src/device.h"
#include "src/protocol.h"

using namespace robogami;

// ------------------------------------------------------------------ arm configuration
#ifndef N_MODULES
#define N_MODULES 3
#endif
const uint8_t N_MOTORS = 3 * N_MODULES;
static_assert(N_MODULES >= 1 && 3 * N_MODULES <= MAX_MOTORS,
              "N_MODULES must fit the protocol's MAX_MOTORS (the limit and state arrays)");
// Module kinds, base first: 0 strong (1.4 N m, 4.8 rad/s), 1 lightweight (0.52 N m, 6.0 rad/s).
const uint8_t MODULE_KIND[N_MODULES] = {0, 0, 0};
const float KIND_SPEED[2] = {4.8f, 6.0f};
const float THETA_MIN = 5.0f * DEG_TO_RAD, THETA_MAX = 85.0f * DEG_TO_RAD;  // Methods
// Calibration: raw encoder count at theta = 0 and the sense of each motor (set per arm).
int32_t ZERO_RAW[N_MOTORS];
int8_t DIRECTION[N_MOTORS];

// ------------------------------------------------------------------ board
#define PC_SERIAL SerialUSB     // native USB port of the Due (baud rate ignored)
#define ESP32_SERIAL Serial2
#define DXL_SERIAL Serial       // the Dynamixel Shield's UART on the Due (pins 0/1)
const int DXL_DIR_PIN = 2;      // Dynamixel Shield direction pin
const uint32_t DXL_BAUD = 1000000;
const uint32_t CONTROL_PERIOD_US = 2500;   // 400 Hz joint PID
const uint32_t STATE_PERIOD_US = 5000;     // 200 Hz JOINT_STATE
const uint32_t JOYSTICK_PERIOD_US = 20000; // 50 Hz JOYSTICK
const uint32_t JOYSTICK_TIMEOUT_US = 200000;
const float PWM_LIMIT = 885.0f;            // X-series Goal PWM range
// X-series control table (Protocol 2.0)
const uint16_t ADDR_GOAL_PWM = 100, ADDR_PRESENT_VELOCITY = 128;
const float RAW_TO_RAD = 2.0f * PI / 4096.0f;
const float VEL_TO_RADS = 0.229f * 2.0f * PI / 60.0f;   // 0.229 rpm per unit

// BNO055 registers (datasheet BST-BNO055-DS000, page 0).
const uint8_t BNO_ADDR = 0x28, BNO_CHIP_ID = 0x00, BNO_CHIP_ID_VALUE = 0xA0;
const uint8_t BNO_GYR_DATA = 0x14, BNO_QUA_DATA = 0x20, BNO_CALIB_STAT = 0x35;
const uint8_t BNO_UNIT_SEL = 0x3B, BNO_OPR_MODE = 0x3D, BNO_MODE_CONFIG = 0x00, BNO_MODE_NDOF = 0x0C;
const float BNO_QUAT_SCALE = 1.0f / 16384.0f;  // 2^14 LSB per unit
const float BNO_GYRO_RPS = 1.0f / 900.0f;      // UNIT_SEL bit 1 set: 900 LSB per rad/s
// The sensor's orientation on the base plate, q_imu_base (w, x, y, z); identity when its
// axes are the base frame's (z along the arm axis).
const float IMU_TO_BASE[4] = {1.0f, 0.0f, 0.0f, 0.0f};

Dynamixel2Arduino dxl(DXL_SERIAL, DXL_DIR_PIN);
using namespace ControlTableItem;

// Sync read of present velocity + present position (8 bytes from address 128) and sync
// write of Goal PWM (2 bytes at address 100), Dynamixel2Arduino >= 0.4 API.
struct __attribute__((packed)) SrData {
  int32_t present_velocity;
  int32_t present_position;
};
SrData sr_data[N_MOTORS];
int16_t sw_pwm[N_MOTORS];
uint8_t sr_pkt_buf[16 + 15 * N_MOTORS];
DYNAMIXEL::InfoSyncReadInst_t sr_infos;
DYNAMIXEL::XELInfoSyncRead_t sr_xels[N_MOTORS];
DYNAMIXEL::InfoSyncWriteInst_t sw_infos;
DYNAMIXEL::XELInfoSyncWrite_t sw_xels[N_MOTORS];

class UsbSink : public FrameSink {
 public:
  void write(const uint8_t* data, size_t len) override {
    // Never block the control loop: a frame that does not fit is dropped (the host's
    // decoder resynchronises; its stale-state check catches a persistent stall).
    if (PC_SERIAL.availableForWrite() >= static_cast<int>(len)) PC_SERIAL.write(data, len);
  }
};

UsbSink sink;
DeviceLimits limits;
DeviceSettings settings;
DeviceCore* device = nullptr;
CascadedPid pid[N_MOTORS];
PidGains gains[N_MOTORS];
StreamDecoder esp32_decoder;
float theta[N_MOTORS], dtheta[N_MOTORS];
float joystick[3] = {0, 0, 0};
uint32_t joystick_us = 0;
bool torque_on = false;
uint32_t next_control = 0, next_state = 0, next_joystick = 0, next_imu = 0;
bool imu_found = false;

static void set_torque(bool on) {
  for (uint8_t i = 0; i < N_MOTORS; ++i) {
    if (on) dxl.torqueOn(i + 1);
    else dxl.torqueOff(i + 1);
    pid[i].reset();
  }
  torque_on = on;
}

static bool read_servos(uint32_t now) {
  uint8_t got = dxl.syncRead(&sr_infos);
  if (got < N_MOTORS) {  // a servo did not answer: latch, torque off (it cannot be commanded)
    device->report(FAULT_MOTOR_TIMEOUT, NO_MOTOR, static_cast<float>(got), now, true);
    return false;
  }
  for (uint8_t k = 0; k < got; ++k) {
    uint8_t i = sr_infos.p_xels[k].id - 1;
    if (i >= N_MOTORS) continue;
    theta[i] = DIRECTION[i] * (sr_data[i].present_position - ZERO_RAW[i]) * RAW_TO_RAD;
    dtheta[i] = DIRECTION[i] * sr_data[i].present_velocity * VEL_TO_RADS;
    if (sr_infos.p_xels[k].error & 0x80) {  // alert bit: read the hardware error status
      int32_t hw = dxl.readControlTableItem(HARDWARE_ERROR_STATUS, i + 1);
      device->report(FAULT_MOTOR_ERROR, i, static_cast<float>(hw), now, true);
    }
  }
  return true;
}

static void write_servos(float dt) {
  const float* td = device->target();
  const float* vd = device->target_velocity();
  for (uint8_t i = 0; i < N_MOTORS; ++i) {
    float u = pid[i].step(gains[i], td[i], vd[i], theta[i], dtheta[i], dt);  // [-1, 1]
    sw_pwm[i] = static_cast<int16_t>(DIRECTION[i] * u * PWM_LIMIT);
  }
  sw_infos.is_info_changed = true;
  dxl.syncWrite(&sw_infos);
}

static void poll_esp32(uint32_t now) {
  Frame f;
  while (ESP32_SERIAL.available()) {
    if (esp32_decoder.push(static_cast<uint8_t>(ESP32_SERIAL.read()), &f) != StreamDecoder::FRAME) continue;
    Joystick j;
    if (f.version == PROTOCOL_VERSION && f.type == MSG_JOYSTICK && j.unpack(f.payload, f.len) && j.connected) {
      for (int k = 0; k < 3; ++k) joystick[k] = j.angles[k];
      joystick_us = now;
    }
  }
}

static bool bno_write(uint8_t reg, uint8_t value) {
  Wire.beginTransmission(BNO_ADDR);
  Wire.write(reg);
  Wire.write(value);
  return Wire.endTransmission() == 0;
}

static bool bno_read(uint8_t reg, uint8_t* out, uint8_t n) {
  Wire.beginTransmission(BNO_ADDR);
  Wire.write(reg);
  if (Wire.endTransmission(0) != 0) return false;  // repeated start
  if (Wire.requestFrom(BNO_ADDR, n) != n) return false;
  for (uint8_t i = 0; i < n; ++i) out[i] = static_cast<uint8_t>(Wire.read());
  return true;
}

static int16_t le16(const uint8_t* p) { return static_cast<int16_t>(p[0] | (p[1] << 8)); }

static void imu_setup() {
  Wire.begin();
  Wire.setClock(400000);
  uint8_t id = 0;
  imu_found = bno_read(BNO_CHIP_ID, &id, 1) && id == BNO_CHIP_ID_VALUE;
  if (!imu_found) return;
  bno_write(BNO_OPR_MODE, BNO_MODE_CONFIG);
  delay(25);
  bno_write(BNO_UNIT_SEL, 0x02);  // gyro in rad/s, the rest default
  bno_write(BNO_OPR_MODE, BNO_MODE_NDOF);
  delay(10);
}

// q = a b (Hamilton product), w first.
static void quat_mul(const float a[4], const float b[4], float q[4]) {
  q[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3];
  q[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2];
  q[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1];
  q[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0];
}

// One MOUNT_IMU: q_world_base = q_world_imu q_imu_base; the gyro rate rotated into the base
// frame (omega_base = q_imu_base* omega_imu q_imu_base). The sensor's system calibration
// status 0 means its fusion has not converged: CALIBRATING. A failed read: SENSOR_ERROR.
static void sample_imu(uint32_t now) {
  const float unit[4] = {1, 0, 0, 0}, zero[3] = {0, 0, 0};
  if (!imu_found) {
    device->send_imu(now, IMU_ABSENT, unit, zero);
    return;
  }
  uint8_t raw[20], calib = 0;
  if (!bno_read(BNO_GYR_DATA, raw, 20) || !bno_read(BNO_CALIB_STAT, &calib, 1)) {
    device->send_imu(now, IMU_SENSOR_ERROR, unit, zero);
    return;
  }
  float q_wi[4], w_i[4] = {0, 0, 0, 0}, q[4];
  for (int k = 0; k < 3; ++k) w_i[k + 1] = le16(raw + 2 * k) * BNO_GYRO_RPS;     // 0x14..0x19
  for (int k = 0; k < 4; ++k) q_wi[k] = le16(raw + 12 + 2 * k) * BNO_QUAT_SCALE;  // 0x20..0x27
  quat_mul(q_wi, IMU_TO_BASE, q);
  const float conj[4] = {IMU_TO_BASE[0], -IMU_TO_BASE[1], -IMU_TO_BASE[2], -IMU_TO_BASE[3]};
  float tmp[4], w_b[4];
  quat_mul(conj, w_i, tmp);
  quat_mul(tmp, IMU_TO_BASE, w_b);
  uint8_t status = (calib >> 6) == 0 ? IMU_CALIBRATING : IMU_OK;
  device->send_imu(now, status, q, w_b + 1);  // the core marks a non-unit q SENSOR_ERROR
}

void setup() {
  PC_SERIAL.begin(0);
  ESP32_SERIAL.begin(115200);
  limits.n_motors = N_MOTORS;
  for (uint8_t i = 0; i < N_MOTORS; ++i) {
    limits.theta_min[i] = THETA_MIN;
    limits.theta_max[i] = THETA_MAX;
    limits.dtheta_max[i] = KIND_SPEED[MODULE_KIND[i / 3]];
    gains[i].v_max = limits.dtheta_max[i];
    ZERO_RAW[i] = 0;
    DIRECTION[i] = 1;
  }
  static DeviceCore core(limits, settings, sink);
  device = &core;

  dxl.begin(DXL_BAUD);
  dxl.setPortProtocolVersion(2.0);
  sr_infos.packet.p_buf = sr_pkt_buf;
  sr_infos.packet.buf_capacity = sizeof(sr_pkt_buf);
  sr_infos.packet.is_completed = false;
  sr_infos.addr = ADDR_PRESENT_VELOCITY;  // present velocity (4) + present position (4)
  sr_infos.addr_length = 8;
  sr_infos.p_xels = sr_xels;
  sr_infos.xel_count = N_MOTORS;
  sw_infos.packet.p_buf = nullptr;        // the library's internal buffer
  sw_infos.packet.is_completed = false;
  sw_infos.addr = ADDR_GOAL_PWM;
  sw_infos.addr_length = 2;
  sw_infos.p_xels = sw_xels;
  sw_infos.xel_count = N_MOTORS;
  for (uint8_t i = 0; i < N_MOTORS; ++i) {
    uint8_t id = i + 1;
    sr_xels[i].id = sw_xels[i].id = id;
    sr_xels[i].p_recv_buf = reinterpret_cast<uint8_t*>(&sr_data[i]);
    sw_pwm[i] = 0;
    sw_xels[i].p_data = reinterpret_cast<uint8_t*>(&sw_pwm[i]);
    if (!dxl.ping(id)) device->report(FAULT_MOTOR_TIMEOUT, i, 0.0f, micros(), true);
    dxl.torqueOff(id);
    dxl.setOperatingMode(id, OP_PWM);  // the Due closes the position and velocity loops
  }
  sr_infos.is_info_changed = sw_infos.is_info_changed = true;
  set_torque(false);
  imu_setup();
  next_control = next_state = next_joystick = next_imu = micros();
}

void loop() {
  uint32_t now = micros();
  // Bytes from the PC are handled as soon as they arrive.
  uint8_t buf[64];
  int n;
  while ((n = PC_SERIAL.available()) > 0) {
    n = PC_SERIAL.readBytes(buf, n > 64 ? 64 : n);
    device->on_bytes(buf, static_cast<size_t>(n), now);
  }
  poll_esp32(now);
  if (static_cast<int32_t>(now - next_control) < 0) return;
  next_control += CONTROL_PERIOD_US;

  bool ok = read_servos(now);
  device->set_measured(theta, dtheta);
  device->update(now);  // watchdog -> hold; queued FAULT reports
  bool want = device->tracking_enabled() && ok;
  if (want != torque_on) set_torque(want);
  if (torque_on) write_servos(CONTROL_PERIOD_US * 1e-6f);

  if (static_cast<int32_t>(now - next_state) >= 0) {
    next_state += STATE_PERIOD_US;
    device->send_state(now);
  }
  if (static_cast<int32_t>(now - next_joystick) >= 0) {
    next_joystick += JOYSTICK_PERIOD_US;
    bool fresh = joystick_us != 0 && now - joystick_us < JOYSTICK_TIMEOUT_US;
    if (!fresh && joystick_us != 0) device->report(FAULT_JOYSTICK_LOST, NO_MOTOR, 0.0f, now, false);
    device->send_joystick(now, fresh, joystick);
  }
  uint16_t imu_hz = device->imu_rate_hz();
  if (imu_hz == 0) {
    next_imu = now;
  } else if (static_cast<int32_t>(now - next_imu) >= 0) {
    next_imu += 1000000u / imu_hz;
    sample_imu(now);
  }
}
