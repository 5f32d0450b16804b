// The network in the model file: save -> load round trips bit for bit, and every corrupt, truncated
// or mismatched file is an InputError that names the file and the field, never a crash.
#include <fstream>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "common/error.h"
#include "models/net_monotone.h"
#include "runtime/model_file.h"
#include "runtime/net_model.h"
#include "runtime/net_test_util.h"

namespace racer {
namespace {

using nlohmann::json;
using test::random_states;
using test::random_weights;
using test::small_spec;
using test::TempDir;

TEST(NetFile, SaveLoadRoundTripIsBitIdentical) {
  const TempDir dir;
  for (const bool sees_current : {true, false}) {
    const NetSpec spec = small_spec(2, 8, 10, 6, 5, sees_current);
    // Weights with full 17-digit mantissas: a lossy number format would change the predictions.
    const NetModel model(sees_current ? "racer" : "racer-past", spec, random_weights(spec, 77, 2.0));
    const auto path = dir.path() / (model.kind() + ".json");
    const json meta = {{"training", {{"epochs", 3}}}};
    save_model(path, model, meta, Overwrite::kNo);

    const LoadedModel loaded = load_model(path);
    ASSERT_EQ(loaded.model->kind(), model.kind());
    EXPECT_EQ(loaded.meta, meta);
    const auto* net = dynamic_cast<const NetModel*>(loaded.model.get());
    ASSERT_NE(net, nullptr);
    EXPECT_EQ(net->spec().seq_sees_current, sees_current);
    EXPECT_EQ(net->spec().seq_std, spec.seq_std);
    EXPECT_EQ(net->spec().phy_mean, spec.phy_mean);
    EXPECT_EQ(net->weights().lstm[1].W_ih, model.weights().lstm[1].W_ih);
    EXPECT_EQ(net->weights().merge_W, model.weights().merge_W);
    EXPECT_EQ(net->weights().out_b, model.weights().out_b);

    const std::size_t n = 50, hl = static_cast<std::size_t>(model.history_length());
    const std::vector<CfState> histories = random_states(n * hl, 12);
    std::vector<double> before(n), after(n);
    model.acceleration_batch(histories, before);
    loaded.model->acceleration_batch(histories, after);
    EXPECT_EQ(before, after);  // bit-identical, not merely close

    // Saving the loaded model again writes the same text (nothing is lost or reordered).
    const auto again = dir.path() / (model.kind() + "_again.json");
    save_model(again, *loaded.model, loaded.meta, Overwrite::kNo);
    EXPECT_EQ(read_file(path), read_file(again));
  }
}

TEST(NetFile, ParamsLayoutIsSelfDescribing) {
  const NetSpec spec = small_spec(1, 2, 3, 2, 2, true);
  const NetModel model("pinn", spec, random_weights(spec, 3));
  const json p = model.params_json();
  EXPECT_EQ(p["spec"]["layers"], 1);
  EXPECT_EQ(p["spec"]["history_length"], 3);
  EXPECT_EQ(p["spec"]["normalisation"]["seq_features"], json({"s", "v", "vl", "r"}));
  EXPECT_EQ(p["spec"]["normalisation"]["phy_features"], json({"v", "s", "r"}));
  const json& phy_W = p["weights"]["phy_W"];
  EXPECT_EQ(phy_W["rows"], 2);
  EXPECT_EQ(phy_W["cols"], 3);
  ASSERT_EQ(phy_W["data"].size(), 6u);
  EXPECT_EQ(phy_W["data"][1].get<double>(), model.weights().phy_W(0, 1));  // row-major
  EXPECT_EQ(phy_W["data"][3].get<double>(), model.weights().phy_W(1, 0));
  EXPECT_EQ(p["weights"]["lstm"][0]["b"]["cols"], 1);
}

// A valid document for a 2-layer net with hidden 8 (4H = 32), dense 6, merge 5.
json valid_doc() {
  const NetSpec spec = small_spec(2, 8, 4, 6, 5, true);
  return model_to_json(NetModel("racer", spec, random_weights(spec, 5)), json::object());
}

struct BadCase {
  std::string name;
  std::function<std::string(json&)> corrupt;  // edits the document, or returns raw text to write
  std::vector<std::string> expected;          // substrings of the error message
};

std::string load_error(const std::filesystem::path& path) {
  try {
    (void)load_model(path);
  } catch (const InputError& e) {
    return e.what();
  }
  return "(loaded without error)";
}

TEST(NetFile, CorruptFilesAreRejectedNamingTheField) {
  const TempDir dir;
  const std::vector<BadCase> cases{
      {"truncated", [](json& d) { const std::string t = d.dump(1); return t.substr(0, t.size() / 2); },
       {"not valid JSON"}},
      {"empty", [](json&) { return std::string(); }, {"not valid JSON"}},
      {"wrong_version", [](json& d) { d["version"] = 2; return std::string(); }, {"'version'", "is 2"}},
      {"unknown_kind", [](json& d) { d["kind"] = "transformer"; return std::string(); },
       {"'kind'", "unknown model kind 'transformer'", "racer-past"}},
      {"missing_weights", [](json& d) { d["params"].erase("weights"); return std::string(); },
       {"'params.weights'", "missing"}},
      {"wrong_shape", [](json& d) { d["params"]["weights"]["lstm"][1]["W_hh"]["cols"] = 7; return std::string(); },
       {"'params.weights.lstm[1].W_hh'", "expected 32x8, got 32x7"}},
      {"nan_as_string", [](json& d) { d["params"]["weights"]["seq_W"]["data"][3] = "NaN"; return std::string(); },
       {"'params.weights.seq_W.data[3]'", "must be a number"}},
      {"null_value", [](json& d) { d["params"]["weights"]["out_b"]["data"][0] = nullptr; return std::string(); },
       {"'params.weights.out_b.data[0]'", "must be a number"}},
      {"negative_std", [](json& d) { d["params"]["spec"]["normalisation"]["seq_std"][1] = -2.0; return std::string(); },
       {"'params.spec.normalisation.seq_std[1]'", "must be finite and > 0"}},
      {"data_length", [](json& d) { d["params"]["weights"]["phy_W"]["data"].erase(0); return std::string(); },
       {"'params.weights.phy_W.data'", "has 17 numbers, expected 6x3 = 18"}},
      {"hidden_zero", [](json& d) { d["params"]["spec"]["hidden"] = 0; return std::string(); },
       {"'params.spec.hidden'", "must be in 1..1024, got 0"}},
      {"huge_layers", [](json& d) { d["params"]["spec"]["layers"] = 1000000000; return std::string(); },
       {"'params.spec.layers'", "must be in 1..16, got 1000000000"}},
      {"layers_vs_lstm", [](json& d) { d["params"]["spec"]["layers"] = 3; return std::string(); },
       {"'params.weights.lstm'", "has 2 layers, but spec.layers is 3"}},
      {"seq_len_float", [](json& d) { d["params"]["spec"]["seq_len"] = 4.5; return std::string(); },
       {"'params.spec.seq_len'", "must be an integer"}},
      {"flag_not_bool", [](json& d) { d["params"]["spec"]["seq_sees_current"] = "yes"; return std::string(); },
       {"'params.spec.seq_sees_current'", "true or false"}},
      {"history_mismatch", [](json& d) { d["params"]["spec"]["history_length"] = 5; return std::string(); },
       {"'params.spec.history_length'", "is 5"}},
      {"feature_order", [](json& d) {
         d["params"]["spec"]["normalisation"]["phy_features"] = {"s", "v", "r"};
         return std::string();
       },
       {"'params.spec.normalisation.phy_features'", "must be [v, s, r]"}},
      {"past_kind_sees_current", [](json& d) { d["kind"] = "racer-past"; return std::string(); },
       {"'params.spec.seq_sees_current'", "racer-past"}},
      {"negative_rows", [](json& d) { d["params"]["weights"]["merge_W"]["rows"] = -5; return std::string(); },
       {"'params.weights.merge_W'", "expected 5x12, got -5x12"}},
      {"missing_bias", [](json& d) { d["params"]["weights"]["lstm"][0].erase("b"); return std::string(); },
       {"'params.weights.lstm[0].b'", "missing"}},
      // nlohmann rejects out-of-range numbers while parsing, so an overflowing weight never
      // reaches the finite check as infinity.
      {"number_overflow", [](json& d) {
         std::string t = d.dump();
         const std::string key = "\"out_b\":{\"cols\":1,\"data\":[";
         const auto at = t.find(key);
         const auto end = t.find(']', at);
         return t.replace(at + key.size(), end - at - key.size(), "1e999");
       },
       {"not valid JSON"}},
      {"mean_missing", [](json& d) { d["params"]["spec"]["normalisation"].erase("phy_mean"); return std::string(); },
       {"'params.spec.normalisation.phy_mean'", "missing"}},
      {"params_array", [](json& d) { d["params"] = json::array(); return std::string(); },
       {"'params'", "must be an object"}},
  };
  ASSERT_GE(cases.size(), 10u);
  for (const auto& c : cases) {
    json doc = valid_doc();
    const std::string raw = c.corrupt(doc);
    const auto path = dir.path() / (c.name + ".json");
    std::ofstream(path) << (raw.empty() && c.name != "empty" ? doc.dump(1) : raw);
    const std::string message = load_error(path);
    EXPECT_NE(message.find(path.string()), std::string::npos) << c.name << ": " << message;
    for (const auto& part : c.expected) {
      EXPECT_NE(message.find(part), std::string::npos) << c.name << ": '" << part << "' not in: " << message;
    }
  }
}

TEST(NetFile, ValidDocumentLoads) {
  // The base of the corrupt cases loads, so each case fails for its own reason only.
  const LoadedModel m = model_from_json(valid_doc(), "valid.json");
  EXPECT_EQ(m.model->kind(), "racer");
  EXPECT_EQ(m.model->history_length(), 4);
}

TEST(NetFile, StreamingNetsSayTheyStreamAndOthersStayAsTheyWere) {
  NetSpec spec = small_spec(1, 4, 3, 2, 2, false);
  spec.monotone = true;
  NetWeights w = random_weights(spec, 6);
  project_monotone(w);
  const json window = model_to_json(NetModel("racer-m", spec, w), json::object());
  EXPECT_FALSE(window["params"]["spec"].contains("streaming"));  // older readers see the same file
  spec.streaming = true;
  json stream = model_to_json(NetModel("racer-s", spec, w), json::object());
  EXPECT_EQ(stream["params"]["spec"]["streaming"], true);
  const LoadedModel m = model_from_json(stream, "s.json");
  EXPECT_EQ(m.model->kind(), "racer-s");
  EXPECT_TRUE(m.model->recurrent());
  auto error = [](const json& doc) -> std::string {
    try {
      model_from_json(doc, "s.json");
    } catch (const InputError& e) {
      return e.what();
    }
    return "(no error)";
  };
  json no_flag = stream;
  no_flag["params"]["spec"].erase("streaming");  // a racer-s file that does not stream
  EXPECT_NE(error(no_flag).find("spec.streaming"), std::string::npos) << error(no_flag);
  json relabelled = stream;
  relabelled["kind"] = "racer-m";  // a streaming net under another kind's name
  EXPECT_NE(error(relabelled).find("only kind 'racer-s'"), std::string::npos) << error(relabelled);
  json bad = stream;
  bad["params"]["spec"]["streaming"] = "yes";
  EXPECT_NE(error(bad).find("spec.streaming"), std::string::npos) << error(bad);
}

// Every truncation and a few thousand random byte edits of a valid file: each either loads or is
// an InputError; anything else (another exception, a crash under the sanitizers) fails the test.
// The libFuzzer target (fuzz/) explores the same entry point far more widely where clang is used.
TEST(NetFile, MutatedFilesNeverCrash) {
  const NetSpec spec = small_spec(1, 2, 2, 2, 2, true);
  const std::string text = model_to_json(NetModel("nn", spec, random_weights(spec, 1)), json::object()).dump();
  std::size_t loaded = 0, rejected = 0;
  auto attempt = [&](const std::string& bytes) {
    const json doc = json::parse(bytes, nullptr, /*allow_exceptions=*/false);
    if (doc.is_discarded()) {
      ++rejected;
      return;
    }
    try {
      const LoadedModel m = model_from_json(doc, "mutant.json");
      const std::vector<CfState> win = random_states(static_cast<std::size_t>(m.model->history_length()), 1);
      (void)m.model->acceleration(win);
      ++loaded;
    } catch (const InputError&) {
      ++rejected;
    }
  };
  for (std::size_t cut = 0; cut < text.size(); ++cut) attempt(text.substr(0, cut));
  std::mt19937_64 rng(2024);
  const std::string alphabet = "0123456789-+.eE\"{}[],: ntrufalsNI";
  for (int k = 0; k < 3000; ++k) {
    std::string m = text;
    const int edits = 1 + static_cast<int>(rng() % 3);
    for (int e = 0; e < edits; ++e) m[rng() % m.size()] = alphabet[rng() % alphabet.size()];
    attempt(m);
  }
  EXPECT_EQ(loaded + rejected, text.size() + 3000);
  EXPECT_GT(rejected, text.size());  // every proper truncation is rejected
  EXPECT_GT(loaded, 0u);             // and some single-digit edits still give a valid model
}

}  // namespace
}  // namespace racer
