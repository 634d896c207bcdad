#include "raytrace/embree_scene.h"

#include <utility>

#include "core/error.h"

namespace lgtsim {

namespace {

const char* ErrorName(RTCError code) {
  switch (code) {
    case RTC_ERROR_NONE: return "no error";
    case RTC_ERROR_UNKNOWN: return "unknown error";
    case RTC_ERROR_INVALID_ARGUMENT: return "invalid argument";
    case RTC_ERROR_INVALID_OPERATION: return "invalid operation";
    case RTC_ERROR_OUT_OF_MEMORY: return "out of memory";
    case RTC_ERROR_UNSUPPORTED_CPU: return "unsupported CPU";
    case RTC_ERROR_CANCELLED: return "cancelled";
  }
  return "unrecognised error code";
}

}  // namespace

// ---- EmbreeDevice -----------------------------------------------------------

EmbreeDevice::EmbreeDevice(const char* config) : log_(std::make_unique<ErrorLog>()) {
  device_ = rtcNewDevice(config);
  if (!device_)
    throw Error(std::string("Embree: cannot create a device: ") + ErrorName(rtcGetDeviceError(nullptr)));
  rtcSetDeviceErrorFunction(device_, &EmbreeDevice::OnError, log_.get());
  ThrowIfError("creating the device");
}

EmbreeDevice::~EmbreeDevice() {
  if (device_) rtcReleaseDevice(device_);
}

EmbreeDevice::EmbreeDevice(EmbreeDevice&& o) noexcept
    : device_(std::exchange(o.device_, nullptr)), log_(std::move(o.log_)) {}

EmbreeDevice& EmbreeDevice::operator=(EmbreeDevice&& o) noexcept {
  if (this != &o) {
    if (device_) rtcReleaseDevice(device_);
    device_ = std::exchange(o.device_, nullptr);
    log_ = std::move(o.log_);
  }
  return *this;
}

void EmbreeDevice::OnError(void* user, RTCError code, const char* message) {
  auto* log = static_cast<ErrorLog*>(user);
  const std::lock_guard<std::mutex> lock(log->mutex);
  if (log->first_message.empty())
    log->first_message = std::string(ErrorName(code)) + (message ? std::string(": ") + message : "");
}

void EmbreeDevice::ThrowIfError(const std::string& during) const {
  const RTCError code = rtcGetDeviceError(device_);
  std::string message;
  {
    const std::lock_guard<std::mutex> lock(log_->mutex);
    message = std::exchange(log_->first_message, std::string());
  }
  if (message.empty() && code != RTC_ERROR_NONE) message = ErrorName(code);
  if (!message.empty()) throw Error("Embree: " + during + ": " + message);
}

// ---- EmbreeGeometry ---------------------------------------------------------

EmbreeGeometry::EmbreeGeometry(const EmbreeDevice& device, RTCGeometryType type) : device_(&device) {
  geometry_ = rtcNewGeometry(device.get(), type);
  device.ThrowIfError("creating a geometry");
  Require(geometry_ != nullptr, "Embree: rtcNewGeometry returned no geometry");
}

EmbreeGeometry::~EmbreeGeometry() {
  if (geometry_) rtcReleaseGeometry(geometry_);
}

EmbreeGeometry::EmbreeGeometry(EmbreeGeometry&& o) noexcept
    : device_(o.device_), geometry_(std::exchange(o.geometry_, nullptr)) {}

EmbreeGeometry& EmbreeGeometry::operator=(EmbreeGeometry&& o) noexcept {
  if (this != &o) {
    if (geometry_) rtcReleaseGeometry(geometry_);
    device_ = o.device_;
    geometry_ = std::exchange(o.geometry_, nullptr);
  }
  return *this;
}

void* EmbreeGeometry::NewBuffer(RTCBufferType type, RTCFormat format, size_t item_bytes, size_t count) {
  void* data = rtcSetNewGeometryBuffer(geometry_, type, 0, format, item_bytes, count);
  device_->ThrowIfError("allocating a geometry buffer of " + std::to_string(count) + " items");
  Require(data != nullptr, "Embree: rtcSetNewGeometryBuffer returned no memory");
  return data;
}

void EmbreeGeometry::Commit() {
  rtcCommitGeometry(geometry_);
  device_->ThrowIfError("committing a geometry");
}

// ---- EmbreeScene ------------------------------------------------------------

EmbreeScene::EmbreeScene(const EmbreeDevice& device, RTCSceneFlags flags, RTCBuildQuality quality)
    : device_(&device) {
  scene_ = rtcNewScene(device.get());
  device.ThrowIfError("creating a scene");
  Require(scene_ != nullptr, "Embree: rtcNewScene returned no scene");
  rtcSetSceneFlags(scene_, flags);
  rtcSetSceneBuildQuality(scene_, quality);
  device.ThrowIfError("setting scene flags");
}

EmbreeScene::~EmbreeScene() {
  if (scene_) rtcReleaseScene(scene_);
}

EmbreeScene::EmbreeScene(EmbreeScene&& o) noexcept
    : device_(o.device_), scene_(std::exchange(o.scene_, nullptr)) {}

EmbreeScene& EmbreeScene::operator=(EmbreeScene&& o) noexcept {
  if (this != &o) {
    if (scene_) rtcReleaseScene(scene_);
    device_ = o.device_;
    scene_ = std::exchange(o.scene_, nullptr);
  }
  return *this;
}

void EmbreeScene::Attach(const EmbreeGeometry& geometry, unsigned id) {
  rtcAttachGeometryByID(scene_, geometry.get(), id);
  device_->ThrowIfError("attaching geometry " + std::to_string(id));
}

void EmbreeScene::Commit() {
  rtcCommitScene(scene_);
  device_->ThrowIfError("building the scene's BVH");
}

}  // namespace lgtsim
