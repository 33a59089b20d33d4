// Robogami Third Arm serial protocol, version 1 (paper, Fig. S8; see protocol.h, docs/protocol.md).
#include "protocol.h"

#include <string.h>

namespace robogami {

namespace {

void put_u16(uint8_t* p, uint16_t v) {
  p[0] = static_cast<uint8_t>(v);
  p[1] = static_cast<uint8_t>(v >> 8);
}
void put_u32(uint8_t* p, uint32_t v) {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<uint8_t>(v >> (8 * i));
}
void put_f32(uint8_t* p, float f) {
  uint32_t bits;
  memcpy(&bits, &f, 4);  // IEEE 754 binary32 on both the Due (Cortex-M3) and the PC
  put_u32(p, bits);
}
uint16_t get_u16(const uint8_t* p) { return static_cast<uint16_t>(p[0] | (p[1] << 8)); }
uint32_t get_u32(const uint8_t* p) {
  return static_cast<uint32_t>(p[0]) | (static_cast<uint32_t>(p[1]) << 8) |
         (static_cast<uint32_t>(p[2]) << 16) | (static_cast<uint32_t>(p[3]) << 24);
}
float get_f32(const uint8_t* p) {
  uint32_t bits = get_u32(p);
  float f;
  memcpy(&f, &bits, 4);
  return f;
}

}  // namespace

// ----------------------------------------------------------------- CRC and COBS
uint16_t crc16(const uint8_t* data, size_t len, uint16_t crc) {
  // CRC-16/CCITT-FALSE, bitwise (9 motors: 78 bytes, ~10 us on the 84 MHz Due).
  for (size_t i = 0; i < len; ++i) {
    crc ^= static_cast<uint16_t>(data[i]) << 8;
    for (int b = 0; b < 8; ++b)
      crc = (crc & 0x8000) ? static_cast<uint16_t>((crc << 1) ^ 0x1021) : static_cast<uint16_t>(crc << 1);
  }
  return crc;
}

size_t cobs_encode(const uint8_t* in, size_t len, uint8_t* out) {
  size_t code_at = 0, o = 1;
  uint8_t code = 1;
  for (size_t i = 0; i < len; ++i) {
    if (in[i] == 0) {
      out[code_at] = code;
      code_at = o++;
      code = 1;
    } else {
      out[o++] = in[i];
      if (++code == 0xFF) {  // a full block of 254 bytes: no implied zero
        out[code_at] = code;
        code_at = o++;
        code = 1;
      }
    }
  }
  out[code_at] = code;
  return o;
}

bool cobs_decode(const uint8_t* in, size_t len, uint8_t* out, size_t cap, size_t* out_len) {
  size_t i = 0, o = 0;
  while (i < len) {
    uint8_t code = in[i];
    if (code == 0 || i + code > len) return false;
    for (size_t k = 1; k < code; ++k) {
      if (in[i + k] == 0 || o >= cap) return false;
      out[o++] = in[i + k];
    }
    i += code;
    if (code != 0xFF && i < len) {
      if (o >= cap) return false;
      out[o++] = 0;
    }
  }
  *out_len = o;
  return true;
}

// ----------------------------------------------------------------- frames
size_t encode_frame(uint8_t type, uint16_t seq, const uint8_t* payload, size_t len,
                    uint8_t* out, size_t cap, uint8_t version) {
  if (len > MAX_PAYLOAD) return 0;
  uint8_t raw[MAX_RAW_FRAME];
  raw[0] = version;
  raw[1] = type;
  put_u16(raw + 2, seq);
  if (len) memcpy(raw + HEADER_LEN, payload, len);
  size_t n = HEADER_LEN + len;
  put_u16(raw + n, crc16(raw, n));
  n += CRC_LEN;
  if (cap < n + n / 254 + 2) return 0;
  size_t e = cobs_encode(raw, n, out);
  out[e++] = 0;
  return e;
}

DecodeError decode_frame(const uint8_t* enc, size_t len, uint8_t* scratch, size_t cap,
                         Frame* out) {
  if (len > MAX_ENCODED_FRAME) return DecodeError::Long;
  size_t n = 0;
  if (!cobs_decode(enc, len, scratch, cap, &n)) return DecodeError::Cobs;
  if (n < HEADER_LEN + CRC_LEN) return DecodeError::Short;
  if (crc16(scratch, n - CRC_LEN) != get_u16(scratch + n - CRC_LEN)) return DecodeError::Crc;
  out->version = scratch[0];
  out->type = scratch[1];
  out->seq = get_u16(scratch + 2);
  out->payload = scratch + HEADER_LEN;
  out->len = n - HEADER_LEN - CRC_LEN;
  return DecodeError::None;
}

StreamDecoder::Result StreamDecoder::push(uint8_t byte, Frame* frame) {
  if (byte != 0) {
    if (skipping_) return NONE;
    if (len_ >= sizeof(buf_)) {  // no delimiter within a frame's length: drop the run
      skipping_ = true;
      len_ = 0;
      ++errors_;
      last_error_ = DecodeError::Long;
      return ERROR;
    }
    buf_[len_++] = byte;
    return NONE;
  }
  if (skipping_) {
    skipping_ = false;
    return NONE;
  }
  size_t n = len_;
  len_ = 0;
  if (n == 0) return NONE;  // idle delimiters
  last_error_ = decode_frame(buf_, n, raw_, sizeof(raw_), frame);
  if (last_error_ != DecodeError::None) {
    ++errors_;
    return ERROR;
  }
  ++frames_;
  return FRAME;
}

// ----------------------------------------------------------------- messages
size_t Hello::pack(uint8_t* out) const {
  out[0] = protocol_version;
  put_u16(out + 1, watchdog_ms);
  put_u16(out + 3, command_rate_hz);
  return 5;
}
bool Hello::unpack(const uint8_t* p, size_t len) {
  if (len != 5) return false;
  protocol_version = p[0];
  watchdog_ms = get_u16(p + 1);
  command_rate_hz = get_u16(p + 3);
  return true;
}

size_t Config::pack(uint8_t* out) const {
  out[0] = protocol_version;
  put_u32(out + 1, firmware_version);
  put_u16(out + 5, watchdog_ms);
  put_u16(out + 7, state_rate_hz);
  out[9] = n_motors;
  uint8_t* p = out + 10;
  for (size_t i = 0; i < n_motors; ++i, p += 12) {  // per motor: min, max, speed
    put_f32(p, theta_min[i]);
    put_f32(p + 4, theta_max[i]);
    put_f32(p + 8, dtheta_max[i]);
  }
  return 10 + 12 * static_cast<size_t>(n_motors);
}
bool Config::unpack(const uint8_t* p, size_t len) {
  if (len < 10) return false;
  uint8_t n = p[9];
  if (n > MAX_MOTORS || len != 10 + 12 * static_cast<size_t>(n)) return false;
  protocol_version = p[0];
  firmware_version = get_u32(p + 1);
  watchdog_ms = get_u16(p + 5);
  state_rate_hz = get_u16(p + 7);
  n_motors = n;
  const uint8_t* q = p + 10;
  for (size_t i = 0; i < n; ++i, q += 12) {
    theta_min[i] = get_f32(q);
    theta_max[i] = get_f32(q + 4);
    dtheta_max[i] = get_f32(q + 8);
  }
  return true;
}

size_t Heartbeat::pack(uint8_t* out) const {
  put_u32(out, t_us);
  return 4;
}
bool Heartbeat::unpack(const uint8_t* p, size_t len) {
  if (len != 4) return false;
  t_us = get_u32(p);
  return true;
}

size_t Enable::pack(uint8_t* out) const {
  out[0] = on;
  return 1;
}
bool Enable::unpack(const uint8_t* p, size_t len) {
  if (len != 1) return false;
  on = p[0];
  return true;
}

size_t ProtectiveStop::pack(uint8_t* out) const {
  out[0] = reason;
  return 1;
}
bool ProtectiveStop::unpack(const uint8_t* p, size_t len) {
  if (len != 1) return false;
  reason = p[0];
  return true;
}

size_t ImuSubscribe::pack(uint8_t* out) const {
  put_u16(out, rate_hz);
  return 2;
}
bool ImuSubscribe::unpack(const uint8_t* p, size_t len) {
  if (len != 2) return false;
  rate_hz = get_u16(p);
  return true;
}

size_t JointCommand::pack(uint8_t* out) const {
  out[0] = n;
  for (size_t i = 0; i < n; ++i) {
    put_f32(out + 1 + 4 * i, theta_d[i]);
    put_f32(out + 1 + 4 * (n + i), dtheta_d[i]);
  }
  return 1 + 8 * static_cast<size_t>(n);
}
bool JointCommand::unpack(const uint8_t* p, size_t len) {
  if (len < 1) return false;
  uint8_t m = p[0];
  if (m > MAX_MOTORS || len != 1 + 8 * static_cast<size_t>(m)) return false;
  n = m;
  for (size_t i = 0; i < m; ++i) {
    theta_d[i] = get_f32(p + 1 + 4 * i);
    dtheta_d[i] = get_f32(p + 1 + 4 * (m + i));
  }
  return true;
}

size_t JointState::pack(uint8_t* out) const {
  put_u32(out, t_us);
  put_u16(out + 4, command_seq);
  out[6] = flags;
  out[7] = n;
  for (size_t i = 0; i < n; ++i) {
    put_f32(out + 8 + 4 * i, theta[i]);
    put_f32(out + 8 + 4 * (n + i), dtheta[i]);
  }
  return 8 + 8 * static_cast<size_t>(n);
}
bool JointState::unpack(const uint8_t* p, size_t len) {
  if (len < 8) return false;
  uint8_t m = p[7];
  if (m > MAX_MOTORS || len != 8 + 8 * static_cast<size_t>(m)) return false;
  t_us = get_u32(p);
  command_seq = get_u16(p + 4);
  flags = p[6];
  n = m;
  for (size_t i = 0; i < m; ++i) {
    theta[i] = get_f32(p + 8 + 4 * i);
    dtheta[i] = get_f32(p + 8 + 4 * (m + i));
  }
  return true;
}

size_t Joystick::pack(uint8_t* out) const {
  put_u32(out, t_us);
  out[4] = connected;
  for (int i = 0; i < 3; ++i) put_f32(out + 5 + 4 * i, angles[i]);
  return 17;
}
bool Joystick::unpack(const uint8_t* p, size_t len) {
  if (len != 17) return false;
  t_us = get_u32(p);
  connected = p[4];
  for (int i = 0; i < 3; ++i) angles[i] = get_f32(p + 5 + 4 * i);
  return true;
}

size_t Fault::pack(uint8_t* out) const {
  out[0] = code;
  out[1] = motor;
  put_u16(out + 2, ref_seq);
  put_u16(out + 4, count);
  put_f32(out + 6, value);
  return 10;
}
bool Fault::unpack(const uint8_t* p, size_t len) {
  if (len != 10) return false;
  code = p[0];
  motor = p[1];
  ref_seq = get_u16(p + 2);
  count = get_u16(p + 4);
  value = get_f32(p + 6);
  return true;
}

size_t MountImu::pack(uint8_t* out) const {
  put_u32(out, t_us);
  out[4] = status;
  for (int i = 0; i < 4; ++i) put_f32(out + 5 + 4 * i, quat_wxyz[i]);
  for (int i = 0; i < 3; ++i) put_f32(out + 21 + 4 * i, omega[i]);
  return 33;
}
bool MountImu::unpack(const uint8_t* p, size_t len) {
  if (len != 33) return false;
  t_us = get_u32(p);
  status = p[4];
  for (int i = 0; i < 4; ++i) quat_wxyz[i] = get_f32(p + 5 + 4 * i);
  for (int i = 0; i < 3; ++i) omega[i] = get_f32(p + 21 + 4 * i);
  return true;
}

}  // namespace robogami
