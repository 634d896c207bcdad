// RAII wrappers for the three Embree 3 handles the ray tracer uses, in the
// order Embree's tutorials/minimal shows them: a device, scenes made on it,
// geometries attached to a scene. Each wrapper releases its handle once, is
// movable and not copyable.
//
// Errors: Embree reports errors through a per-device callback, called from
// inside its C API. Throwing through that C boundary is not safe, so the
// callback only records the first message; every wrapper call that can fail
// (device creation, buffer allocation, commit) then calls
// EmbreeDevice::ThrowIfError, which turns the recorded message (or
// rtcGetDeviceError's code) into lgtsim::Error, the project's one error
// convention. Hot-path queries (rtcIntersect*) are checked once per trace.
#pragma once
#include <embree3/rtcore.h>

#include <memory>
#include <mutex>
#include <string>

namespace lgtsim {

class EmbreeDevice {
 public:
  // `config` is Embree's device configuration string (nullptr = defaults).
  explicit EmbreeDevice(const char* config = nullptr);
  ~EmbreeDevice();
  EmbreeDevice(EmbreeDevice&& other) noexcept;
  EmbreeDevice& operator=(EmbreeDevice&& other) noexcept;
  EmbreeDevice(const EmbreeDevice&) = delete;
  EmbreeDevice& operator=(const EmbreeDevice&) = delete;

  RTCDevice get() const { return device_; }
  // Throws lgtsim::Error("Embree: <during>: <message>") when the device has
  // recorded an error since the last check, and clears it.
  void ThrowIfError(const std::string& during) const;

 private:
  struct ErrorLog {
    std::mutex mutex;
    std::string first_message;
  };
  static void OnError(void* user, RTCError code, const char* message);
  RTCDevice device_ = nullptr;
  std::unique_ptr<ErrorLog> log_;  // heap, so the callback's pointer survives moves
};

class EmbreeGeometry {
 public:
  EmbreeGeometry(const EmbreeDevice& device, RTCGeometryType type);
  ~EmbreeGeometry();
  EmbreeGeometry(EmbreeGeometry&& other) noexcept;
  EmbreeGeometry& operator=(EmbreeGeometry&& other) noexcept;
  EmbreeGeometry(const EmbreeGeometry&) = delete;
  EmbreeGeometry& operator=(const EmbreeGeometry&) = delete;

  RTCGeometry get() const { return geometry_; }
  // Allocates an Embree-owned buffer of `count` items of `item_bytes` (with
  // the padding Embree needs) and returns it for filling.
  void* NewBuffer(RTCBufferType type, RTCFormat format, size_t item_bytes, size_t count);
  void Commit();

 private:
  const EmbreeDevice* device_ = nullptr;
  RTCGeometry geometry_ = nullptr;
};

class EmbreeScene {
 public:
  EmbreeScene(const EmbreeDevice& device, RTCSceneFlags flags, RTCBuildQuality quality);
  ~EmbreeScene();
  EmbreeScene(EmbreeScene&& other) noexcept;
  EmbreeScene& operator=(EmbreeScene&& other) noexcept;
  EmbreeScene(const EmbreeScene&) = delete;
  EmbreeScene& operator=(const EmbreeScene&) = delete;

  RTCScene get() const { return scene_; }
  // Attaches a committed geometry under the given ID (the scene keeps its own
  // reference, so the wrapper may then go out of scope).
  void Attach(const EmbreeGeometry& geometry, unsigned id);
  // Builds the BVH.
  void Commit();

 private:
  const EmbreeDevice* device_ = nullptr;
  RTCScene scene_ = nullptr;
};

}  // namespace lgtsim
