# ETH/UCY data. source: a local directory or an http(s) URL base; every file is checked against
# idc/data/eth_ucy.sha256. IDC_DATA_SOURCE overrides the default.
source: ${oc.env:IDC_DATA_SOURCE,https://raw.githubusercontent.com/StanfordASL/Trajectron-plus-plus/1031c7bd1a444273af378c1ec1dcca907ba59830/experiments/pedestrians/raw/raw} # idc data fetch copies or downloads from here
dt:                    # sampling interval per scene [s]; ETH's 10-frame step is 0.667 s (see its README)
  zara01: 0.4          # [s]
  zara02: 0.4          # [s]
  eth: 0.6666666666666666 # [s]
