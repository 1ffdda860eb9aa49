#include "dnmap/config.hpp"

#include <gtest/gtest.h>

#include "pipeline_test_util.hpp"

namespace dnmap {
namespace {
using test_util::error_of;

TEST(Config, DefaultsAreThePapersMaiCityValues) {
  const PipelineConfig c;
  EXPECT_FLOAT_EQ(c.model.sigma, 0.05f);
  EXPECT_EQ(c.sampling.surface_samples, 3);
  EXPECT_EQ(c.sampling.free_samples, 6);
  EXPECT_FLOAT_EQ(c.sampling.band_sigmas, 3.0f);
  EXPECT_EQ(c.train.iterations, 20000);
  EXPECT_EQ(c.train.batch, 8192);
  EXPECT_FLOAT_EQ(c.train.lr, 0.01f);
  EXPECT_EQ(c.train.lr_drop_iteration, 10000);
  EXPECT_FLOAT_EQ(c.train.lr * c.train.lr_drop_factor, 0.001f);
  EXPECT_FLOAT_EQ(c.train.eikonal_weight, 0.1f);
  EXPECT_EQ(c.model.feature_dim, 8);
  EXPECT_EQ(c.model.feature_levels, 3);
  EXPECT_EQ(c.model.hidden_dim, 32);
  EXPECT_FLOAT_EQ(c.model.leaf_size, 0.2f);
  EXPECT_FLOAT_EQ(c.mesh.resolution, 0.1f);
  EXPECT_EQ(c.mesh.min_component_triangles, 0);
  EXPECT_FLOAT_EQ(c.data.preprocess.voxel_size, 0.05f);
  EXPECT_FLOAT_EQ(c.eval.threshold, 0.1f);
  EXPECT_FLOAT_EQ(c.eval.trunc_acc, 0.2f);
  EXPECT_FLOAT_EQ(c.eval.trunc_com, 2.0f);
  EXPECT_FLOAT_EQ(c.eval.downsample, 0.02f);
  EXPECT_NO_THROW(c.validate());
  EXPECT_FLOAT_EQ(c.sampling_config().sigma, 0.05f);
}

TEST(Config, YamlRoundTripOfEveryKey) {
  PipelineConfig c;
  apply_yaml(c,
             "model:\n  bits: 6\n  mode: shine\n  sigma: 0.1\n  efficient: false\n"
             "sampling:\n  free_mode: uniform\n  begin_ratio: 0.3\n"
             "train:\n  iterations: 500\n  lr: 0.02\ndata:\n  pose_file: /tmp/p.txt\n  holdout: 5\n",
             "test.yaml");
  EXPECT_EQ(c.model.bits, 6);
  EXPECT_EQ(c.model.mode, FeatureMode::kShine);
  EXPECT_FALSE(c.model.efficient);
  EXPECT_EQ(c.sampling.free_mode, FreeSpaceMode::kUniform);  // the default is depth_ratio
  EXPECT_FLOAT_EQ(c.sampling_config().sigma, 0.1f);
  EXPECT_EQ(c.data.pose_file, "/tmp/p.txt");
  PipelineConfig d;
  apply_yaml(d, to_yaml(c), "printed");
  for (const auto& k : config_keys())
    EXPECT_EQ(get_config_value(d, k.name), get_config_value(c, k.name)) << k.name;
}

TEST(Config, EngineConfigsComeFromTheKeys) {
  PipelineConfig c;
  for (const char* kv : {"model.mode=dnmap-discrete",
                         "model.bits=6",
                         "model.feature_dim=4",
                         "model.sigma=0.1",
                         "model.leaf_size=0.3",
                         "model.feature_levels=2",
                         "model.hidden_dim=16",
                         "model.seed=9",
                         "model.efficient=false",
                         "train.iterations=77",
                         "train.batch=512",
                         "train.lr=0.02",
                         "train.lr_drop_iteration=30",
                         "train.lr_drop_factor=0.5",
                         "train.weight_decay=0.001",
                         "train.eikonal_weight=0.3",
                         "train.freeze_shared=true",
                         "train.threads=1",
                         "train.seed=5",
                         "train.beta1=0.8",
                         "train.beta2=0.95",
                         "train.eps=1e-8"})
    apply_override(c, kv);
  const ModelConfig& m = c.model;
  EXPECT_EQ(m.mode, FeatureMode::kDnmapDiscrete);
  EXPECT_EQ(m.bits, 6);
  EXPECT_EQ(m.feature_dim, 4);
  EXPECT_FLOAT_EQ(m.sigma, 0.1f);
  EXPECT_FLOAT_EQ(m.leaf_size, 0.3f);
  EXPECT_EQ(m.feature_levels, 2);
  EXPECT_EQ(m.hidden_dim, 16);
  EXPECT_EQ(m.seed, 9u);
  EXPECT_FALSE(m.efficient);
  const TrainConfig& t = c.train;
  EXPECT_EQ(t.iterations, 77);
  EXPECT_EQ(t.batch, 512);
  EXPECT_FLOAT_EQ(t.lr, 0.02f);
  EXPECT_EQ(t.lr_drop_iteration, 30);
  EXPECT_FLOAT_EQ(t.lr_drop_factor, 0.5f);
  EXPECT_FLOAT_EQ(t.weight_decay, 0.001f);
  EXPECT_FLOAT_EQ(t.eikonal_weight, 0.3f);
  EXPECT_TRUE(t.freeze_shared);
  EXPECT_EQ(t.threads, 1);
  EXPECT_EQ(t.seed, 5u);
  EXPECT_FLOAT_EQ(t.beta1, 0.8f);
  EXPECT_FLOAT_EQ(t.beta2, 0.95f);
  EXPECT_FLOAT_EQ(t.eps, 1e-8f);
  EXPECT_FLOAT_EQ(c.sampling_config().sigma, 0.1f);
}

TEST(Config, OverridesOnTop) {
  PipelineConfig c;
  apply_override(c, "train.batch=1024");
  apply_override(c, "mesh.resolution=0.05");
  EXPECT_EQ(c.train.batch, 1024);
  EXPECT_FLOAT_EQ(c.mesh.resolution, 0.05f);
  EXPECT_NE(error_of([&] { apply_override(c, "train.batch"); }).find("section.key=value"), std::string::npos);
}

TEST(Config, ErrorsNameTheKeyAndRange) {
  PipelineConfig c;
  std::string msg = error_of([&] { apply_override(c, "model.bits=17"); });
  EXPECT_NE(msg.find("model.bits"), std::string::npos) << msg;
  EXPECT_NE(msg.find("[1, 16]"), std::string::npos) << msg;
  msg = error_of([&] { apply_override(c, "model.sigma=0"); });
  EXPECT_NE(msg.find("model.sigma"), std::string::npos) << msg;
  EXPECT_NE(msg.find("(0, 10]"), std::string::npos) << msg;
  msg = error_of([&] { apply_override(c, "model.bitz=4"); });
  EXPECT_NE(msg.find("unknown config key 'model.bitz'"), std::string::npos) << msg;
  EXPECT_NE(msg.find("bits"), std::string::npos) << "lists the section's keys: " << msg;
  msg = error_of([&] { apply_override(c, "modle.bits=4"); });
  EXPECT_NE(msg.find("unknown config section"), std::string::npos) << msg;
  msg = error_of([&] { apply_override(c, "train.batch=many"); });
  EXPECT_NE(msg.find("train.batch"), std::string::npos) << msg;
  msg = error_of([&] { apply_override(c, "model.mode=octree"); });
  EXPECT_NE(msg.find("dnmap-discrete"), std::string::npos) << msg;
  msg = error_of([&] { apply_override(c, "model.efficient=maybe"); });
  EXPECT_NE(msg.find("true | false"), std::string::npos) << msg;
  msg = error_of([&] { apply_yaml(c, "model:\n  bits: 4\n  leaf_size: -1\n", "my.yaml"); });
  EXPECT_NE(msg.find("my.yaml:3"), std::string::npos) << msg;
  EXPECT_NE(msg.find("model.leaf_size"), std::string::npos) << msg;
  msg = error_of([&] { apply_yaml(c, "train:\n  lr: [1, 2]\n", "my.yaml"); });
  EXPECT_NE(msg.find("train.lr"), std::string::npos) << msg;
  msg = error_of([&] { apply_yaml(c, "train: 3\n", "my.yaml"); });
  EXPECT_NE(msg.find("must be a map"), std::string::npos) << msg;
  msg = error_of([&] { apply_yaml(c, "train:\n  lr: 0.1\n   bad: [\n", "broken.yaml"); });
  EXPECT_NE(msg.find("broken.yaml"), std::string::npos) << msg;
  msg = error_of([&] {
    PipelineConfig q;
    apply_override(q, "model.mode=vq");
    apply_override(q, "model.bits=13");
    q.validate();
  });
  EXPECT_NE(msg.find("bits"), std::string::npos) << msg;
  EXPECT_NE(msg.find("vq"), std::string::npos) << msg;
  PipelineConfig v;
  v.data.holdout = 1;
  msg = error_of([&] { v.validate(); });
  EXPECT_NE(msg.find("data.holdout"), std::string::npos) << msg;
}

// A key that is no scalar made yaml-cpp throw its own exception past apply_yaml (dnmap reported an
// "internal error"); it is a malformed config naming the file and line.
TEST(Config, KeysThatAreNoScalarsAreMalformedConfigs) {
  for (const std::string text : {"? [a, b]\n: {x: 1}\n", "data:\n  ? [first, frame]\n  : 3\n"}) {
    PipelineConfig c;
    try {
      apply_yaml(c, text, "bad.yaml");
      ADD_FAILURE() << "accepted: " << text;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("bad.yaml:"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("malformed config"), std::string::npos) << e.what();
    }
  }
}

}  // namespace
}  // namespace dnmap
