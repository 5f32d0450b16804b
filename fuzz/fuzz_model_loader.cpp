// libFuzzer target for the model-file loader (runtime/model_file.h): any byte string is parsed and
// validated exactly as load_model() does after reading a file. The contract under test: a file is
// either a valid model, which then evaluates without crashing, or an InputError; any other
// exception, crash, sanitizer report, leak or hang is a bug.
//   fuzz_model_loader -max_total_time=60 CORPUS_DIR fuzz/seeds/model_loader
#include <cstddef>
#include <cstdint>
#include <vector>

#include <nlohmann/json.hpp>

#include "common/error.h"
#include "runtime/model_file.h"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const nlohmann::json doc = nlohmann::json::parse(data, data + size, nullptr, /*allow_exceptions=*/false);
  if (doc.is_discarded()) return 0;
  try {
    const racer::LoadedModel loaded = racer::model_from_json(doc, "fuzz-input.json");
    // A loaded model must also evaluate and serialise: the loader may not accept what the runtime
    // cannot handle.
    const auto& model = *loaded.model;
    std::vector<racer::CfState> history(static_cast<std::size_t>(model.history_length()), {20.0, 15.0, 14.0});
    volatile double a = model.acceleration(history);
    (void)a;
    (void)racer::model_to_json(model, loaded.meta).dump();
  } catch (const racer::InputError&) {
    // Rejected with a message: the expected outcome for a bad file.
  }
  return 0;
}
