# The training env on HouseExpo's train split (never the test split).
# The maps are not shipped: `python -m explore.maps.download` puts json.tar.gz at
# data/houseexpo/json.tar.gz (or $EXPLORE_HOUSEEXPO).
# Id lists are shipped with explore (explore/maps/ids/): pass a list's name or any id file.
source: houseexpo
houseexpo_path: ${oc.env:EXPLORE_HOUSEEXPO,data/houseexpo/json.tar.gz}
id_file: map_id_train                 # HouseExpo's official train split
eval_id_file: small_medium_train_200  # held out from training (train-split validation houses)
num_maps: null          # train on the first num_maps ids of id_file (null: all); eval ids are left out
