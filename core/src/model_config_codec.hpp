#pragma once
// The model configuration as the .dnm body (version 3) and the map delta body store it, 25 bytes: one
// encoder and one decoder for both formats. W has put<T>(v); R has get<T>(field) and fail(why).
#include <cstdint>
#include <string>

#include "dnmap/model_config.hpp"
#include "dnmap/types.hpp"

namespace dnmap {

template <class W>
void put_model_config(W& w, const ModelConfig& c) {
  w.put(c.leaf_size);
  w.put(static_cast<uint8_t>(c.feature_levels));
  w.put(static_cast<uint8_t>(c.feature_dim));
  w.put(static_cast<uint8_t>(c.bits));
  w.put(static_cast<uint8_t>(c.mode));
  w.put(static_cast<uint16_t>(c.hidden_dim));
  w.put(c.sigma);
  w.put(static_cast<uint8_t>(c.efficient));
  w.put(c.seed);
  w.put(static_cast<uint8_t>(c.half_continuous));
  w.put(static_cast<uint8_t>(c.interpolation));
}

// The older, shorter forms the .dnm reader still accepts.
enum class ModelConfigForm {
  kNoHalfFlag,       // .dnm version 1, 23 bytes: continuous rows in float32, smoothstep interpolation
  kNoInterpolation,  // .dnm version 2, 24 bytes: smoothstep interpolation
  kCurrent,          // 25 bytes
};

template <class R>
ModelConfig get_model_config(R& r, ModelConfigForm form) {
  ModelConfig c;
  c.leaf_size = r.template get<float>("leaf_size");
  c.feature_levels = r.template get<uint8_t>("feature_levels");
  c.feature_dim = r.template get<uint8_t>("feature_dim");
  c.bits = r.template get<uint8_t>("bits");
  const auto mode = r.template get<uint8_t>("mode");
  if (mode > static_cast<uint8_t>(FeatureMode::kDecompositionNaive))
    r.fail("unknown feature mode " + std::to_string(mode));
  c.mode = static_cast<FeatureMode>(mode);
  c.hidden_dim = r.template get<uint16_t>("hidden_dim");
  c.sigma = r.template get<float>("sigma");
  c.efficient = r.template get<uint8_t>("efficient") != 0;
  c.seed = r.template get<uint64_t>("seed");
  c.half_continuous = false;
  if (form != ModelConfigForm::kNoHalfFlag) {
    const auto half = r.template get<uint8_t>("half_continuous");
    if (half > 1) r.fail("half_continuous flag " + std::to_string(half) + " is not 0 or 1");
    c.half_continuous = half != 0;
  }
  c.interpolation = Interpolation::kSmoothstep;  // what every map before the field was trained with
  if (form == ModelConfigForm::kCurrent) {
    const auto interp = r.template get<uint8_t>("interpolation");
    if (interp > static_cast<uint8_t>(Interpolation::kTrilinear))
      r.fail("unknown interpolation " + std::to_string(interp));
    c.interpolation = static_cast<Interpolation>(interp);
  }
  try {
    c.validate();
  } catch (const Error& e) {
    r.fail(e.what());
  }
  return c;
}

}  // namespace dnmap
