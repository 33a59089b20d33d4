// Declarations-only stand-in for the Arduino SAM core's Wire (TWI / I2C master), for
// `make sketch-check` (nothing is linked or run). The core's signatures.
#ifndef WIRE_STUB_H
#define WIRE_STUB_H
#include <stddef.h>
#include <stdint.h>

class TwoWire {
 public:
  void begin(void);
  void setClock(uint32_t frequency);
  void beginTransmission(uint8_t address);
  uint8_t endTransmission(uint8_t sendStop);
  uint8_t endTransmission(void);
  uint8_t requestFrom(uint8_t address, uint8_t quantity);
  size_t write(uint8_t data);
  int available(void);
  int read(void);
};

extern TwoWire Wire;

#endif
