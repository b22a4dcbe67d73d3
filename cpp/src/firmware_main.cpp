// Firmware-style example for a Cortex-M4F: the force observer stepped in the 20 kHz sample interrupt
// (SysTick here; a timer or ADC end-of-conversion interrupt in a real board).
//
// The sample path is a stub: g_sample is where the ADC/DMA leaves (Uy, Uz, y, z) [V, V, um, um] and
// g_force where the controller reads (Fy, Fz) [mN]; volatile so the build keeps the real data flow.
// A real stack is never demagnetised at power-up: the first kRestSamples samples (20 ms at 50 us, the
// actuator at rest at 0 V with no contact) are averaged, then main() starts the observer from the
// remanent state that explains that displacement (piezo_uio_start_at_rest: a fixed amount of work, no
// heap) and the interrupt steps it from then on (g_force is 0 until then).
// Built by tools/firmware_check.sh with arm-none-eabi-g++ (-mcpu=cortex-m4 -mfpu=fpv4-sp-d16
// -mfloat-abi=hard -Os -fno-exceptions -fno-rtti, newlib nano, startup_cortex_m4f.cpp, cortex_m4f.ld).
#include <cstdint>

#include "piezo_uio_c.h"

extern "C" {
volatile float g_sample[4];     //!< Uy, Uz [V], y, z [um] of the current sample (written by the ADC/DMA)
volatile float g_force[2];      //!< Fy, Fz [mN] estimate of the last sample
volatile std::uint32_t g_status; //!< status flags of the last step (piezo_uio_status)
volatile std::uint32_t g_errors; //!< steps that returned an error
volatile float g_remanent[2];    //!< remanent displacement found at power-up [um]
volatile std::int32_t g_start_status; //!< status of the start at rest (piezo_uio_status)
}

namespace {

piezo_uio_ctx* g_obs = nullptr;

constexpr std::uint32_t kRestSamples = 400;  //!< samples averaged at rest before the start (20 ms at 50 us)
enum Phase : std::uint32_t { kAveraging = 0, kStarting = 1, kRunning = 2 };
volatile std::uint32_t g_phase = kAveraging;
volatile std::uint32_t g_rest_count = 0;
volatile float g_rest_sum[2];  //!< sums of y, z over the rest samples [um]

// SysTick registers (ARMv7-M architecture reference manual, B3.3)
volatile std::uint32_t& reg(std::uintptr_t addr) { return *reinterpret_cast<volatile std::uint32_t*>(addr); }
constexpr std::uintptr_t kSysTickCtrl = 0xE000E010u;
constexpr std::uintptr_t kSysTickLoad = 0xE000E014u;
constexpr std::uintptr_t kSysTickVal = 0xE000E018u;
constexpr std::uint32_t kCoreClockHz = 168000000u;  // e.g. an STM32F4 at full speed

}  // namespace

extern "C" void SysTick_Handler(void) {
  if (g_phase != kRunning) {  // power-up: average the displacement at rest, then wait for main's start
    if (g_phase == kAveraging) {
      g_rest_sum[0] = g_rest_sum[0] + g_sample[2];
      g_rest_sum[1] = g_rest_sum[1] + g_sample[3];
      g_rest_count = g_rest_count + 1u;
      if (g_rest_count == kRestSamples) g_phase = kStarting;
    }
    return;
  }
  float fy = 0.0f, fz = 0.0f;
  const int st = piezo_uio_step(g_obs, g_sample[0], g_sample[1], g_sample[2], g_sample[3], &fy, &fz);
  g_force[0] = fy;
  g_force[1] = fz;
  g_status = static_cast<std::uint32_t>(st);
  if (st >= PIEZO_UIO_NOT_CONFIGURED) g_errors = g_errors + 1u;
}

int main() {
  if (piezo_uio_init(&g_obs) != PIEZO_UIO_OK) {
    for (;;) {
    }  // parameters refused: stay here (a real board would signal it)
  }
  // 50 us for the paper's model; in float (the FPU's precision: 8400 cycles exactly), so that no soft
  // double arithmetic is linked (2 KB of flash)
  const float ts = static_cast<float>(piezo_uio_sample_time());
  reg(kSysTickLoad) = static_cast<std::uint32_t>(ts * static_cast<float>(kCoreClockHz) + 0.5f) - 1u;
  reg(kSysTickVal) = 0u;
  reg(kSysTickCtrl) = 0x7u;  // processor clock, interrupt, enable
  while (g_phase != kStarting) {
    __asm volatile("wfi");
  }
  float v[2] = {0.0f, 0.0f}, rem[2] = {0.0f, 0.0f};
  const float n = static_cast<float>(kRestSamples);
  g_start_status = piezo_uio_start_at_rest(g_obs, g_rest_sum[0] / n, g_rest_sum[1] / n, v, rem);
  g_remanent[0] = rem[0];
  g_remanent[1] = rem[1];
  g_phase = kRunning;  // (a refused start leaves the demagnetised state of init: the estimate runs anyway)
  for (;;) {
    __asm volatile("wfi");
  }
}
