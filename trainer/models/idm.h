#pragma once
// placeholder: IDM is written by the calibration work (see calibrate/)
#include "models/car_following_model.h"
#include "common/json_fields.h"
namespace racer {
struct IdmModel { static std::unique_ptr<CarFollowingModel> from_json(const nlohmann::json&, const JsonFields& f) { f.fail("kind", "idm not built yet"); } };
}
