// Robogami Third Arm serial protocol, version 1: the Arduino Due's side (paper, Fig. S8 and
// Methods "Robogami Third Arm: Design and Capacity": the PC sends desired values to the Due;
// the paper gives no protocol, this one is ours).
//
// Portable C++ (no Arduino headers), compiled on the Due by the sketch and on
// the PC by test/Makefile. The byte layout is the one of
// srlplan/backends/protocol.py and docs/protocol.md:
//
//   COBS( version:u8 | type:u8 | seq:u16 | payload | crc:u16 ) 0x00
//
// little-endian; CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) over
// version..payload; angles float32 rad, velocities float32 rad/s.
#ifndef ROBOGAMI_PROTOCOL_H
#define ROBOGAMI_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

namespace robogami {

constexpr uint8_t PROTOCOL_VERSION = 1;
constexpr size_t MAX_MOTORS = 36;                        // 12 modules
constexpr size_t MAX_PAYLOAD = 16 + 12 * MAX_MOTORS;     // CONFIG is the largest
constexpr size_t HEADER_LEN = 4;
constexpr size_t CRC_LEN = 2;
constexpr size_t MAX_RAW_FRAME = HEADER_LEN + MAX_PAYLOAD + CRC_LEN;
constexpr size_t MAX_ENCODED_FRAME = MAX_RAW_FRAME + MAX_RAW_FRAME / 254 + 1;
constexpr size_t MAX_WIRE_FRAME = MAX_ENCODED_FRAME + 1;  // with the delimiter
constexpr uint8_t NO_MOTOR = 0xFF;

enum MsgType : uint8_t {
  MSG_HELLO = 0x01,
  MSG_CONFIG = 0x02,
  MSG_HEARTBEAT = 0x03,
  MSG_ENABLE = 0x10,
  MSG_JOINT_COMMAND = 0x11,
  MSG_PROTECTIVE_STOP = 0x12,
  MSG_IMU_SUBSCRIBE = 0x13,
  MSG_JOINT_STATE = 0x20,
  MSG_JOYSTICK = 0x21,
  MSG_FAULT = 0x22,
  MSG_MOUNT_IMU = 0x23,
};

// MOUNT_IMU status: only IMU_OK samples may be used as the mount's orientation.
enum ImuStatus : uint8_t {
  IMU_OK = 0,
  IMU_CALIBRATING = 1,
  IMU_SENSOR_ERROR = 2,
  IMU_ABSENT = 3,
};
constexpr uint16_t IMU_RATE_MIN_HZ = 100, IMU_RATE_MAX_HZ = 200;

enum StatusFlag : uint8_t {
  FLAG_ENABLED = 0x01,
  FLAG_HOLDING = 0x02,
  FLAG_STOPPED = 0x04,
  FLAG_FAULTED = 0x08,
  FLAG_SESSION = 0x10,
};

enum FaultCode : uint8_t {
  FAULT_BAD_FRAME = 1,
  FAULT_VERSION_MISMATCH = 2,
  FAULT_UNKNOWN_TYPE = 3,
  FAULT_BAD_PAYLOAD = 4,
  FAULT_WATCHDOG = 5,
  FAULT_OUT_OF_RANGE = 6,
  FAULT_BAD_COMMAND = 7,
  FAULT_NOT_ENABLED = 8,
  FAULT_MOTOR_ERROR = 9,
  FAULT_MOTOR_TIMEOUT = 10,
  FAULT_JOYSTICK_LOST = 11,
  FAULT_CODE_COUNT = 12,
};

enum class DecodeError : uint8_t { None = 0, Cobs, Short, Long, Crc };

// ----------------------------------------------------------------- CRC and COBS
uint16_t crc16(const uint8_t* data, size_t len, uint16_t crc = 0xFFFF);
// Encodes len bytes; out needs len + len / 254 + 1 bytes. Returns the output length.
size_t cobs_encode(const uint8_t* in, size_t len, uint8_t* out);
// Decodes len bytes (no delimiter) into out (capacity cap). false on a malformed block.
bool cobs_decode(const uint8_t* in, size_t len, uint8_t* out, size_t cap, size_t* out_len);

// ----------------------------------------------------------------- frames
struct Frame {
  uint8_t version;
  uint8_t type;
  uint16_t seq;
  const uint8_t* payload;  // points into the decoder's buffer
  size_t len;
};

// Header + payload + CRC, COBS, delimiter into out (capacity cap). 0 when it does not fit.
size_t encode_frame(uint8_t type, uint16_t seq, const uint8_t* payload, size_t len,
                    uint8_t* out, size_t cap, uint8_t version = PROTOCOL_VERSION);
// Decodes one COBS frame without its delimiter; scratch holds the raw bytes.
DecodeError decode_frame(const uint8_t* enc, size_t len, uint8_t* scratch, size_t cap,
                         Frame* out);

// Byte-at-a-time decoder: resynchronises at the next 0x00 after any corruption.
class StreamDecoder {
 public:
  enum Result : uint8_t { NONE = 0, FRAME, ERROR };
  // Feed one byte; on FRAME *frame is valid until the next push, on ERROR last_error() tells.
  Result push(uint8_t byte, Frame* frame);
  DecodeError last_error() const { return last_error_; }
  uint32_t frames() const { return frames_; }
  uint32_t errors() const { return errors_; }

 private:
  uint8_t buf_[MAX_ENCODED_FRAME];
  uint8_t raw_[MAX_RAW_FRAME];
  size_t len_ = 0;
  bool skipping_ = false;
  DecodeError last_error_ = DecodeError::None;
  uint32_t frames_ = 0;
  uint32_t errors_ = 0;
};

// ----------------------------------------------------------------- messages
// Each pack() writes the payload and returns its length; unpack() checks the length.
struct Hello {
  uint8_t protocol_version = PROTOCOL_VERSION;
  uint16_t watchdog_ms = 0;
  uint16_t command_rate_hz = 200;
  size_t pack(uint8_t* out) const;
  bool unpack(const uint8_t* p, size_t len);
};

struct Config {
  uint8_t protocol_version = PROTOCOL_VERSION;
  uint32_t firmware_version = 0;
  uint16_t watchdog_ms = 25;
  uint16_t state_rate_hz = 200;
  uint8_t n_motors = 0;
  float theta_min[MAX_MOTORS];
  float theta_max[MAX_MOTORS];
  float dtheta_max[MAX_MOTORS];
  size_t pack(uint8_t* out) const;
  bool unpack(const uint8_t* p, size_t len);
};

struct Heartbeat {
  uint32_t t_us = 0;
  size_t pack(uint8_t* out) const;
  bool unpack(const uint8_t* p, size_t len);
};

struct Enable {
  uint8_t on = 1;
  size_t pack(uint8_t* out) const;
  bool unpack(const uint8_t* p, size_t len);
};

struct ProtectiveStop {
  uint8_t reason = 0;
  size_t pack(uint8_t* out) const;
  bool unpack(const uint8_t* p, size_t len);
};

// IMU_SUBSCRIBE: stream MOUNT_IMU at rate_hz (clamped to 100-200 Hz; 0 stops it).
struct ImuSubscribe {
  uint16_t rate_hz = 100;
  size_t pack(uint8_t* out) const;
  bool unpack(const uint8_t* p, size_t len);
};

struct JointCommand {
  uint8_t n = 0;
  float theta_d[MAX_MOTORS];
  float dtheta_d[MAX_MOTORS];
  size_t pack(uint8_t* out) const;
  bool unpack(const uint8_t* p, size_t len);
};

struct JointState {
  uint32_t t_us = 0;
  uint16_t command_seq = 0;
  uint8_t flags = 0;
  uint8_t n = 0;
  float theta[MAX_MOTORS];
  float dtheta[MAX_MOTORS];
  size_t pack(uint8_t* out) const;
  bool unpack(const uint8_t* p, size_t len);
};

struct Joystick {
  uint32_t t_us = 0;
  uint8_t connected = 0;
  float angles[3] = {0, 0, 0};
  size_t pack(uint8_t* out) const;
  bool unpack(const uint8_t* p, size_t len);
};

struct Fault {
  uint8_t code = 0;
  uint8_t motor = NO_MOTOR;
  uint16_t ref_seq = 0;
  uint16_t count = 1;
  float value = 0.0f;
  size_t pack(uint8_t* out) const;
  bool unpack(const uint8_t* p, size_t len);
};

// MOUNT_IMU: R_world_base as a unit quaternion (w, x, y, z) and the gyro rate [rad/s,
// base frame], sampled at t_us (device clock, the JOINT_STATE clock).
struct MountImu {
  uint32_t t_us = 0;
  uint8_t status = IMU_ABSENT;
  float quat_wxyz[4] = {1, 0, 0, 0};
  float omega[3] = {0, 0, 0};
  size_t pack(uint8_t* out) const;
  bool unpack(const uint8_t* p, size_t len);
};

// Packs msg and frames it; returns the wire length (0 when it does not fit).
template <class M>
size_t encode_message(uint8_t type, const M& msg, uint16_t seq, uint8_t* out, size_t cap) {
  uint8_t payload[MAX_PAYLOAD];
  size_t n = msg.pack(payload);
  return encode_frame(type, seq, payload, n, out, cap);
}

}  // namespace robogami

#endif  // ROBOGAMI_PROTOCOL_H
